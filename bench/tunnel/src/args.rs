//! `--flag value` pairs, checked against the flags a command knows.

use crate::error::Error;
use std::collections::BTreeMap;
use std::str::FromStr;

pub struct Args(BTreeMap<String, String>);

impl Args {
    /// Parses `argv` (every flag takes one value); an unknown or repeated flag is refused.
    pub fn parse(argv: &[String], known: &[&str]) -> Result<Args, Error> {
        let mut map = BTreeMap::new();
        let mut it = argv.iter();
        while let Some(flag) = it.next() {
            let name = flag
                .strip_prefix("--")
                .filter(|n| known.contains(n))
                .ok_or_else(|| Error::Usage(format!("unknown argument `{flag}`")))?;
            let value = it.next().ok_or_else(|| Error::Usage(format!("{flag} needs a value")))?;
            if map.insert(name.to_string(), value.clone()).is_some() {
                return Err(Error::Usage(format!("{flag} is given twice")));
            }
        }
        Ok(Args(map))
    }

    pub fn text(&self, name: &str) -> Option<&str> {
        self.0.get(name).map(String::as_str)
    }

    pub fn required(&self, name: &str) -> Result<&str, Error> {
        self.text(name).ok_or_else(|| Error::Usage(format!("--{name} is required")))
    }

    /// The value of `--name` as a `T`, or `default` when it is not given.
    pub fn number<T: FromStr>(&self, name: &str, default: T) -> Result<T, Error> {
        match self.text(name) {
            None => Ok(default),
            Some(v) => v.parse().map_err(|_| Error::Usage(format!("--{name} `{v}` is not a valid number"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn argv(s: &[&str]) -> Vec<String> {
        s.iter().map(|a| a.to_string()).collect()
    }

    #[test]
    fn flags_parse_and_bad_ones_are_refused() {
        let a = Args::parse(&argv(&["--ticks", "30", "--out", "x"]), &["ticks", "out"]).unwrap();
        assert_eq!(a.number("ticks", 0u32).unwrap(), 30);
        assert_eq!(a.number("robots", 10u32).unwrap(), 10);
        assert_eq!(a.required("out").unwrap(), "x");
        assert!(a.required("wake").is_err());
        assert!(Args::parse(&argv(&["--nope", "1"]), &["ticks"]).is_err());
        assert!(Args::parse(&argv(&["--ticks"]), &["ticks"]).is_err());
        assert!(Args::parse(&argv(&["--ticks", "1", "--ticks", "2"]), &["ticks"]).is_err());
        let bad = Args::parse(&argv(&["--ticks", "many"]), &["ticks"]).unwrap();
        assert!(bad.number("ticks", 0u32).is_err());
    }
}
