//! Invalid fault plans and soak flags: one line on stderr naming the problem, exit code 2, never
//! a panic, and no process started (no output folder).

use covey_tests::{assert_refused, covey, stderr, Scratch};

/// (case, plan file text, text the error must contain)
const PLANS: &[(&str, &str, &str)] = &[
    ("syntax error", "[restart\npolicy = \"never\"\n", "not valid"),
    ("unknown key", "colour = \"red\"\n", "unknown field `colour`"),
    (
        "unknown key in a fault",
        "[[fault]]\nat_s = 1\naction = \"kill\"\nprocess = \"oracle\"\nwhen = 2\n",
        "when",
    ),
    ("wrong type", "[[fault]]\nat_s = \"soon\"\naction = \"kill\"\nprocess = \"oracle\"\n", "at_s"),
    ("unknown policy", "[restart]\npolicy = \"sometimes\"\n", "sometimes"),
    ("unknown action", "[[fault]]\nat_s = 1\naction = \"poke\"\nprocess = \"oracle\"\n", "poke"),
    ("unknown process", "[[fault]]\nat_s = 1\naction = \"kill\"\nprocess = \"sensor\"\n", "fault[0].process"),
    ("robot out of range", "[[fault]]\nat_s = 1\naction = \"kill\"\nprocess = \"robot-99\"\n", "robot 99"),
    (
        "fault after the run",
        "[[fault]]\nat_s = 500\naction = \"kill\"\nprocess = \"oracle\"\n",
        "fault[0].at_s",
    ),
    ("negative time", "[[fault]]\nat_s = -2\naction = \"kill\"\nprocess = \"oracle\"\n", "fault[0].at_s"),
    (
        "stop without for_s",
        "[[fault]]\nat_s = 1\naction = \"stop\"\nprocess = \"robot-1\"\n",
        "fault[0].for_s",
    ),
    (
        "zero freeze",
        "[[fault]]\nat_s = 1\naction = \"stop\"\nprocess = \"robot-1\"\nfor_s = 0\n",
        "fault[0].for_s",
    ),
    ("fraction above one", "[kill_robots]\nfraction = 1.5\n", "kill_robots.fraction"),
    ("too many robots", "[kill_robots]\ncount = 50\n", "kill_robots.count"),
    ("fraction and count", "[kill_robots]\nfraction = 0.1\ncount = 2\n", "kill_robots"),
    ("window backwards", "[kill_robots]\nfraction = 0.1\nfrom_s = 20\nto_s = 5\n", "kill_robots.to_s"),
    ("backoff below one", "[restart]\nbackoff = 0.5\n", "restart.backoff"),
    ("negative delay", "[restart]\ndelay_s = -1\n", "restart.delay_s"),
    ("cap below delay", "[restart]\ndelay_s = 5\nmax_delay_s = 1\n", "restart.max_delay_s"),
    ("negative restarts", "[restart]\nmax_restarts = -1\n", "max_restarts"),
];

#[test]
fn invalid_fault_plans_fail_with_one_line_naming_the_problem() {
    let dir = Scratch::new("bad-plans");
    for (i, (case, text, expect)) in PLANS.iter().enumerate() {
        let plan = dir.join(&format!("plan{i}.toml"));
        std::fs::write(&plan, text).unwrap();
        let out = dir.join(&format!("out{i}"));
        let o = covey(
            &[
                "soak",
                "--preset",
                "paper-consensus",
                "--duration",
                "30",
                "--faults",
                plan.to_str().unwrap(),
                "--out",
                out.to_str().unwrap(),
                "--quiet",
            ],
            dir.path(),
        );
        assert_refused(case, &o, expect);
        assert!(!out.exists(), "{case}: an output folder was created for an invalid plan");
    }
}

#[test]
fn invalid_soak_flags_fail_with_one_line_naming_the_flag() {
    let dir = Scratch::new("bad-soak-flags");
    let out = dir.join("out");
    let out_s = out.to_str().unwrap().to_string();
    let cases: &[(&str, &[&str], &str)] = &[
        ("missing plan file", &["--faults", "no-such-plan.toml"], "no-such-plan.toml"),
        ("unknown duration unit", &["--duration", "3d"], "--duration"),
        ("zero duration", &["--duration", "0"], "--duration"),
        ("zero rate", &["--rate-hz", "0"], "--rate-hz"),
        ("kill fraction above one", &["--kill-robots", "2"], "kill_robots.fraction"),
        ("kill after the end", &["--kill-oracle-at", "100"], "at_s"),
        ("warm-up past the end", &["--warmup", "90"], "--warmup"),
        ("negative restart delay", &["--restart-delay", "-1"], "--restart-delay"),
        ("unknown restart policy", &["--restart", "maybe"], "maybe"),
        ("zero robots", &["--robots", "0"], "robots.count"),
        ("zero sampling", &["--sample-every", "0"], "--sample-every"),
    ];
    for (case, extra, expect) in cases {
        let mut args = vec!["soak", "--preset", "paper-consensus", "--duration", "30", "--out", &out_s, "-q"];
        args.extend_from_slice(extra);
        let o = covey(&args, dir.path());
        assert_refused(case, &o, expect);
        assert!(!out.exists(), "{case}: an output folder was created");
    }
    let o = covey(&["soak", "--duration", "30"], dir.path());
    assert_eq!(o.status.code(), Some(2), "no scenario: {}", stderr(&o));
}
