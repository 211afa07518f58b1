//! `covey top`: the command line of the live view (covey-top does the work).

use crate::Failure;
use clap::Args;
use covey_top::TopError;

#[derive(Args, Debug)]
pub struct TopArgs {
    /// The run: its output folder (or its processes/ folder), or the iceoryx2 prefix of a run
    /// that is going (`cvy<pid>x<nonce>_`, as its summary and run.json name it).
    run: String,
    /// Print one snapshot and exit (after a second look a beat later, so rates are known).
    #[arg(long)]
    once: bool,
    /// With --once: the snapshot as JSON instead of the screen as text.
    #[arg(long, requires = "once")]
    json: bool,
    /// With --once: the width of the screen drawn as text.
    #[arg(long, default_value_t = 120, requires = "once", value_parser = clap::value_parser!(u16).range(60..=1000))]
    width: u16,
    /// With --once: the height of the screen drawn as text.
    #[arg(long, default_value_t = 40, requires = "once", value_parser = clap::value_parser!(u16).range(20..=1000))]
    height: u16,
}

fn failure(e: TopError) -> Failure {
    match e {
        TopError::NotARun { .. } => Failure::BadInput(e.to_string()),
        TopError::Terminal(_) | TopError::Signals(_) => Failure::Run(e.to_string()),
    }
}

pub fn run(args: TopArgs) -> Result<(), Failure> {
    if args.once {
        let text = covey_top::once(&args.run, args.json, args.width, args.height).map_err(failure)?;
        print!("{text}");
        Ok(())
    } else {
        covey_top::interactive(&args.run).map_err(failure)
    }
}
