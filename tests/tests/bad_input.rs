//! Invalid scenarios: one line on stderr naming the problem, exit code 2, never a panic, and
//! nothing written.

use covey_tests::{assert_edits_refused, assert_refused, covey, stderr, Scratch};

const PRESET: &str = include_str!("../../presets/paper-consensus.toml");

/// (case, edit of the preset text: (find, replace), text the error must contain)
const CASES: &[(&str, (&str, &str), &str)] = &[
    (
        "non-convex region",
        (
            "[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]",
            "[[0.0, 0.0], [1.0, 0.0], [0.3, 0.3], [0.0, 1.0]]",
        ),
        "region.vertices",
    ),
    (
        "two-vertex region",
        ("[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]", "[[0.0, 0.0], [1.0, 0.0]]"),
        "region.vertices",
    ),
    (
        "collinear region",
        ("[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]", "[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]"),
        "region.vertices",
    ),
    (
        "self-intersecting region",
        (
            "[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]",
            "[[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]",
        ),
        "region.vertices",
    ),
    ("a_min zero", ("a_min = 0.1", "a_min = 0.0"), "controller.a_min"),
    ("a_min negative", ("a_min = 0.1", "a_min = -1.0"), "controller.a_min"),
    ("true weight below a_min", ("weights = [100.0, 0.1,", "weights = [100.0, 0.05,"), "truth.weights[1]"),
    ("too few weights", ("weights = [100.0, 0.1,", "weights = [0.1,"), "truth.weights"),
    ("too many weights", ("weights = [100.0, 0.1,", "weights = [1.0, 1.0, 100.0, 0.1,"), "truth.weights"),
    ("zero robots", ("count = 20", "count = 0"), "robots.count"),
    ("negative robots", ("count = 20", "count = -3"), "count"),
    ("zero dt", ("dt = 0.01", "dt = 0.0"), "time.dt"),
    ("negative dt", ("dt = 0.01", "dt = -0.01"), "time.dt"),
    ("NaN gain", ("k = 3.0", "k = nan"), "controller.k"),
    ("infinite gamma", ("gamma = 100.0", "gamma = inf"), "controller.gamma"),
    ("NaN vertex", ("[1.0, 1.0], [0.0, 1.0]]", "[1.0, nan], [0.0, 1.0]]"), "region.vertices"),
    ("infinite weight", ("100.0]", "inf]"), "truth.weights[8]"),
    ("unknown key", ("seed = 47", "seed = 47\nspeed = 4"), "unknown field `speed`"),
    ("unknown table", ("[time]", "[clock]\nrate = 3\n\n[time]"), "unknown field `clock`"),
    ("wrong type", ("count = 20", "count = \"twenty\""), "count"),
    ("syntax error", ("k = 3.0", "k = = 3.0"), "line"),
    ("missing table", ("[truth]", "[unused]"), "unused"),
    ("unknown law", ("law = \"consensus\"", "law = \"flocking\""), "flocking"),
    ("consensus without zeta", ("zeta = 5.0", ""), "controller.zeta"),
    ("zero zeta", ("zeta = 5.0", "zeta = 0.0"), "controller.zeta"),
    ("k dt above one", ("k = 3.0", "k = 300.0"), "controller.k"),
    ("zero sigma", ("sigma = 0.18", "sigma = 0.0"), "basis.sigma"),
    ("unknown weighting", ("kind = \"constant\"", "kind = \"sometimes\""), "sometimes"),
    (
        "negative forgetting rate",
        ("kind = \"constant\"\nvalue = 1.0", "kind = \"forgetting\"\nrate = -1.0"),
        "weighting",
    ),
    (
        "explicit position outside",
        (
            "count = 20\nplacement = \"uniform\"",
            "placement = \"explicit\"\npositions = [[0.5, 0.5], [1.5, 0.5]]",
        ),
        "robots.positions[1]",
    ),
    ("zero duration", ("duration = 30.0", "duration = 0.0"), "time.duration"),
    ("zero output cadence", ("output_every = 1", "output_every = 0"), "time.output_every"),
    (
        "grid points with exact",
        ("method = \"exact\"", "method = \"exact\"\ngrid_points = 7"),
        "integration.grid_points",
    ),
    (
        "unknown projection",
        ("method = \"exact\"", "method = \"exact\"\nprojection = \"squash\""),
        "integration.projection",
    ),
];

#[test]
fn invalid_scenarios_fail_with_one_line_naming_the_field() {
    assert_edits_refused(&Scratch::new("bad-input"), "simulate", PRESET, CASES);
}

#[test]
fn missing_file_unknown_preset_and_bad_flags() {
    let dir = Scratch::new("bad-args");
    let o = covey(&["simulate", "no-such-file.toml"], dir.path());
    assert_refused("missing file", &o, "no-such-file.toml");
    let o = covey(&["simulate", "--preset", "paper-nothing"], dir.path());
    assert_refused("unknown preset", &o, "paper-consensus");
    let o = covey(&["simulate", "--preset", "paper-consensus", "--robots", "0"], dir.path());
    assert_refused("zero robots flag", &o, "robots.count");
    let o = covey(&["simulate", "--preset", "paper-consensus", "--duration", "-1"], dir.path());
    assert_refused("negative duration flag", &o, "time.duration");
    let o = covey(&["simulate", "--preset", "paper-consensus", "--duration", "NaN"], dir.path());
    assert_refused("NaN duration flag", &o, "time.duration");
    let o = covey(&["simulate"], dir.path());
    assert_eq!(o.status.code(), Some(2), "no scenario at all: {}", stderr(&o));
    let o = covey(&["convergence", "--preset", "paper-basic", "--dt", "0.01,-1"], dir.path());
    assert_refused("negative step", &o, "--dt");
    let o = covey(&["convergence", "--preset", "paper-basic", "--dt", "0.5"], dir.path());
    assert_refused("step too long for k", &o, "controller.k");
}

/// Bad input to the commands across hosts is refused as everywhere else, before anything
/// starts: exit 2, one line naming the flag, no output folder.
#[test]
fn runs_across_hosts_refuse_bad_input_before_anything_starts() {
    let dir = Scratch::new("bad-hosts-args");
    let out = dir.join("out");
    let (out_arg, mcap) = (out.display().to_string(), dir.join("run.mcap").display().to_string());
    let run = ["run", "--preset", "paper-consensus", "--duration", "1", "--out", &out_arg];
    let soak =
        ["soak", "--preset", "paper-consensus", "--robots", "4", "--duration", "5s", "--out", &out_arg];
    let host = [
        "host",
        "--preset",
        "paper-consensus",
        "--duration",
        "1",
        "--hosts",
        "2",
        "--host",
        "0",
        "--out",
        &out_arg,
    ];
    let with = |base: &[&str], extra: &[&str]| -> Vec<String> {
        base.iter().chain(extra).map(|a| a.to_string()).collect()
    };
    let cases: Vec<(&str, Vec<String>, &str)> = vec![
        ("run --hosts --record", with(&run, &["--hosts", "2", "--record", &mcap]), "--record"),
        ("run --hosts --foxglove", with(&run, &["--hosts", "2", "--foxglove"]), "--foxglove"),
        ("soak --hosts --record", with(&soak, &["--hosts", "2", "--record", &mcap]), "--record"),
        ("soak: more hosts than robots", with(&soak, &["--hosts", "5"]), "--hosts 5"),
        ("soak --tls without --hosts", with(&soak, &["--tls"]), "--hosts"),
        (
            "host: endpoint without a protocol",
            with(&host, &["--listen", "127.0.0.1:7447"]),
            "--listen 127.0.0.1:7447",
        ),
        (
            "host: empty connect address",
            with(&host, &["--listen", "tcp/127.0.0.1:0", "--connect", "tcp/"]),
            "--connect tcp/",
        ),
        (
            "host: unknown bridge flag",
            with(&host, &["--listen", "tcp/127.0.0.1:0", "--bridge-arg=--bogus"]),
            "--bridge-arg",
        ),
        (
            "host: a bridge loss above 1",
            with(&host, &["--listen", "tcp/127.0.0.1:0", "--bridge-arg=--loss", "--bridge-arg=2"]),
            "--bridge-arg",
        ),
        (
            "host: a bridge certificate folder without the files",
            with(
                &host,
                &["--listen", "tcp/127.0.0.1:0", "--bridge-arg=--tls", "--bridge-arg=/no/such/folder"],
            ),
            "/no/such/folder",
        ),
    ];
    for (case, args, expect) in cases {
        let o = covey(&args, dir.path());
        assert_refused(case, &o, expect);
        assert!(!out.exists(), "{case}: an output folder was created");
    }
}
