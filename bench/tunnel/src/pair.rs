//! Two network namespaces joined by one veth pair, made as `covey bench --hosts` makes them
//! (both ends created inside the namespaces, nothing added to the machine's own network), and
//! deleted on drop (the veths go with them).

use crate::error::Error;
use std::process::Command;

pub fn ip(args: &[&str]) -> Result<(), Error> {
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| Error::Ip { args: args.join(" "), detail: e.to_string() })?;
    if o.status.success() {
        Ok(())
    } else {
        Err(Error::Ip { args: args.join(" "), detail: String::from_utf8_lossy(&o.stderr).trim().into() })
    }
}

pub struct Pair {
    /// Host 0's and host 1's namespace.
    pub ns: [String; 2],
    /// Host 0's and host 1's address on the link.
    pub addresses: [String; 2],
    interfaces: [String; 2],
    made: Vec<String>,
}

impl Pair {
    /// Namespaces `<stem>h0` and `<stem>h1` (covey's names: a crashed bench's are swept by the
    /// next `covey run --hosts`), joined on 10.77.0.0/30 as covey's first link.
    pub fn new(stem: &str) -> Result<Pair, Error> {
        let link = covey_node::hosts::links(2)[0];
        let (a, b) = link.addresses();
        let (ia, ib) = link.interfaces();
        let mut pair = Pair {
            ns: [format!("{stem}h0"), format!("{stem}h1")],
            addresses: [a, b],
            interfaces: [ia, ib],
            made: Vec::new(),
        };
        for n in pair.ns.clone() {
            ip(&["netns", "add", &n])?;
            pair.made.push(n.clone());
            ip(&["-n", &n, "link", "set", "lo", "up"])?;
        }
        let [n0, n1] = &pair.ns;
        let [i0, i1] = &pair.interfaces;
        ip(&["link", "add", i0, "netns", n0, "type", "veth", "peer", "name", i1, "netns", n1])?;
        for h in 0..2 {
            let (n, i) = (&pair.ns[h], &pair.interfaces[h]);
            ip(&["-n", n, "addr", "add", &format!("{}/30", pair.addresses[h]), "dev", i])?;
            ip(&["-n", n, "link", "set", i, "up"])?;
        }
        Ok(pair)
    }

    /// Bytes host `h`'s end of the veth has sent (its /proc/net/dev transmit counter).
    pub fn tx_bytes(&self, h: usize) -> u64 {
        let o = Command::new("ip").args(["netns", "exec", &self.ns[h], "cat", "/proc/net/dev"]).output();
        let text = o.map(|o| String::from_utf8_lossy(&o.stdout).into_owned()).unwrap_or_default();
        let me = format!("{}:", self.interfaces[h]);
        text.lines()
            .find_map(|l| l.trim().strip_prefix(&me).map(str::to_string))
            .and_then(|rest| rest.split_whitespace().nth(8).and_then(|v| v.parse().ok()))
            .unwrap_or(0)
    }
}

impl Drop for Pair {
    fn drop(&mut self) {
        for n in &self.made {
            let _ = ip(&["netns", "del", n]);
        }
    }
}
