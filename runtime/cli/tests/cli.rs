//! The command line itself (this test also makes `cargo test` build the `covey` binary that the
//! end-to-end tests in `tests/` run).

use std::process::Command;

fn covey(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_covey")).args(args).output().expect("covey starts")
}

#[test]
fn help_lists_the_subcommands() {
    let o = covey(&["--help"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for sub in ["simulate", "paper", "presets"] {
        assert!(text.contains(sub), "--help does not mention {sub}:\n{text}");
    }
}

#[test]
fn presets_lists_both_paper_presets() {
    let o = covey(&["presets"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("paper-consensus") && text.contains("paper-basic"), "{text}");
}

#[test]
fn unknown_subcommand_is_a_usage_error() {
    let o = covey(&["fly"]);
    assert_eq!(o.status.code(), Some(2));
}
