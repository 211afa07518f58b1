//! Tests of a manifest's `[[host]]` tables and `[link_budget]`: the forms that give robots to
//! hosts, the settings and budgets each host gets, a bad key or value refused on one line
//! naming it, and the per-link checks judged from a links' report.

use super::hosts::checks_of;
use super::manifest::Manifest;
use super::manifest_hosts::{HostEntry, LinkBudget};
use super::Deployment;
use crate::hosts::links::{LinkRow, LinksReport};
use covey_node::counters::Percentiles;
use covey_node::hosts::Assignment;

const EXAMPLE: &str = include_str!("../../../manifests/rehearsal-hosts.toml");

/// `text` written to a file of its own (named after `label`) and loaded.
pub(super) fn load(label: &str, text: &str) -> Result<Deployment, String> {
    let dir = std::env::temp_dir().join(format!("covey-manifest-hosts-{}-{label}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.toml");
    std::fs::write(&path, text).unwrap();
    let r = Manifest::load(&path).map_err(|e| e.to_string());
    std::fs::remove_dir_all(&dir).unwrap();
    r
}

/// `text` without its `[link_budget]` table.
fn without_link_budget(text: &str) -> String {
    text.replacen("[link_budget]\nlatency_p99_ms = 50.0    # one period at 20 Hz\nloss_pct = 1.0\n", "", 1)
}

/// `text` without its `[process.bridge]` table (a bridge needs hosts).
fn without_bridge(text: &str) -> String {
    let at = text.find("# Each host's bridge").expect("the example's [process.bridge]");
    let end = at + text[at..].find("\n\n").expect("a blank line after it") + 2;
    format!("{}{}", &text[..at], &text[end..])
}

/// The example with its `[budgets]` replaced by an `[mcu]` (a manifest that runs no swarm).
fn mcu_instead_of_budgets() -> String {
    let (head, rest) = EXAMPLE.split_at(EXAMPLE.find("[budgets]").unwrap());
    let tail = &rest[rest.find("# Every link").unwrap()..];
    let mcu = "[mcu]\nfirmware = \"fw\"\nclock_mhz = 168.0\ncycles_per_instruction = 1.5\nrobot = 0\nsteps = [0]\n\n";
    format!("{head}{mcu}{tail}")
}

/// The example with its three `[[host]]` tables replaced by `hosts`.
fn with_hosts(hosts: &str) -> String {
    let at = EXAMPLE.find("# A robot computer").expect("the example's hosts");
    format!("{}{hosts}", &EXAMPLE[..at])
}

#[test]
fn the_example_gives_each_host_its_robots_cpus_and_link_budget() {
    let d = load("example", EXAMPLE).unwrap();
    let h = d.hosts.expect("the example runs across hosts");
    assert_eq!(h.assignment, Assignment::Listed(vec![vec![0, 1, 2], vec![3, 4, 5], vec![6, 7, 8]]));
    let robots: Vec<&Vec<u32>> = h.hosts.iter().map(|x| &x.robots).collect();
    assert_eq!(robots, [&vec![0, 1, 2], &vec![3, 4, 5], &vec![6, 7, 8]]);
    for (x, cpus) in h.hosts.iter().zip([vec![0], vec![1], vec![0, 1]]) {
        let s = &x.launch.settings;
        assert_eq!(
            (&s.robot.cpus, &s.oracle.cpus, &s.discovery.cpus),
            (&cpus, &cpus, &cpus),
            "host {}",
            x.id
        );
        // Everything else is [process.*]'s.
        assert_eq!(s.robot.priority, d.launch.settings.robot.priority);
        assert_eq!(s.oracle.lock_memory, d.launch.settings.oracle.lock_memory);
    }
    let budgets: Vec<LinkBudget> = h.hosts.iter().map(|x| x.link_budget).collect();
    let default = LinkBudget { latency_p99_ms: Some(50.0), loss_pct: Some(1.0) };
    let host_2 = LinkBudget { latency_p99_ms: Some(40.0), loss_pct: Some(1.0) };
    assert_eq!(budgets, [default, default, host_2], "[link_budget] filled in key by key");
    // Without [[host]] the manifest rehearses one machine.
    let one = without_bridge(&without_link_budget(&with_hosts("")));
    assert!(load("one", &one).unwrap().hosts.is_none());
}

#[test]
fn robots_are_given_as_lists_as_counts_or_by_the_swarms_rule() {
    let counts = with_hosts("[[host]]\nrobots = 4\n[[host]]\nrobots = 3\n[[host]]\nrobots = 2\n");
    let h = load("counts", &counts).unwrap().hosts.unwrap();
    assert_eq!(h.assignment, Assignment::Listed(vec![vec![0, 1, 2, 3], vec![4, 5, 6], vec![7, 8]]));
    let dealt = with_hosts("[[host]]\n[[host]]\ncpus = [1]\n");
    let d = load("round-robin", &dealt).unwrap();
    let h = d.hosts.unwrap();
    assert_eq!(h.assignment, Assignment::RoundRobin);
    assert_eq!(h.hosts[1].robots, [1, 3, 5, 7]);
    assert_eq!(
        h.hosts[0].launch.settings.robot.cpus, d.launch.settings.robot.cpus,
        "no cpus: [process.robots]'s"
    );
    let region = dealt.replace("seed = 47", "seed = 47\nassign = \"region\"");
    let d = load("region", &region).unwrap();
    let h = d.hosts.unwrap();
    assert_eq!(h.assignment, Assignment::Region);
    let x = |r: &u32| d.scenario.initial_positions[*r as usize].x;
    let west = h.hosts[0].robots.iter().map(x).fold(f64::MIN, f64::max);
    let east = h.hosts[1].robots.iter().map(x).fold(f64::MAX, f64::min);
    assert!(west <= east, "host 0 the westmost strip");
}

#[test]
fn bad_hosts_are_refused_on_one_line_naming_the_key() {
    let three = |a: &str, b: &str, c: &str| {
        with_hosts(&format!("[[host]]\nrobots = {a}\n[[host]]\nrobots = {b}\n[[host]]\nrobots = {c}\n"))
    };
    let cases: Vec<(&str, String, &str)> = vec![
        ("unknown key", EXAMPLE.replacen("cpus = [1]", "cpus = [1]\ncores = 2", 1), "`cores = 2`: unknown field `cores`, expected one of `robots`, `cpus`, `link_budget`"),
        (
            "unknown budget key",
            EXAMPLE.replacen("latency_p99_ms = 40.0", "latency_ms = 40.0", 1),
            "unknown field `latency_ms`, expected `latency_p99_ms` or `loss_pct`",
        ),
        (
            "robots of a wrong type",
            EXAMPLE.replacen("robots = [3, 4, 5]", "robots = \"three\"", 1),
            "`robots = \"three\"`: invalid type: string \"three\", expected a list of robot ids or a count of robots",
        ),
        ("a negative count", three("-1", "4", "4"), "expected a list of robot ids or a count of robots"),
        ("a negative id", three("[0, -1]", "[1]", "[2]"), "invalid value: integer `-1`, expected u32"),
        ("overlapping lists", three("[0, 1, 2]", "[2, 3, 4, 5]", "[6, 7, 8]"), "manifest: `host[1].robots` names robot 2, which host[0] carries already"),
        ("a robot twice on one host", three("[0, 1, 1, 2]", "[3, 4, 5]", "[6, 7, 8]"), "`host[0].robots` names robot 1, which this host carries already"),
        ("a robot out of range", three("[0, 1, 2]", "[3, 4, 5]", "[6, 7, 8, 9]"), "`host[2].robots` names robot 9, but the swarm has robots 0..9"),
        ("a robot on no host", three("[0, 1, 2]", "[3, 5]", "[6, 7, 8]"), "`host` leaves robot 4 on no host: every robot of 0..9 must be on exactly one [[host]]"),
        ("an empty list", three("[0, 1, 2, 3, 4, 5]", "[]", "[6, 7, 8]"), "`host[1].robots` is empty"),
        ("counts too many", three("4", "4", "4"), "`host[2].robots` brings the hosts' counts to 12, but the swarm has 9 robots"),
        ("counts too few", three("3", "3", "2"), "`host[2].robots` leaves robot 8 on no host"),
        ("a zero count", three("0", "5", "4"), "`host[0].robots` must be at least 1"),
        ("a count beside lists", three("[0, 1, 2]", "3", "[6, 7, 8]"), "`host[1].robots` is a count where host[0].robots is a list"),
        ("robots on some hosts only", with_hosts("[[host]]\nrobots = [0, 1, 2, 3]\n[[host]]\n"), "`host[1].robots` is missing"),
        (
            "a rule beside lists",
            EXAMPLE.replacen("seed = 47", "seed = 47\nassign = \"region\"", 1),
            "`swarm.assign` deals robots to hosts, but every [[host]] gives its own",
        ),
        ("an unknown rule", with_hosts("[[host]]\n[[host]]\n").replacen("seed = 47", "seed = 47\nassign = \"nearest\"", 1), "unknown variant `nearest`, expected `round-robin` or `region`"),
        ("one host", with_hosts("[[host]]\nrobots = 9\n"), "manifest: `host` names one host: a rehearsal across hosts needs at least 2 [[host]] tables"),
        ("more hosts than robots", with_hosts("[[host]]\n[[host]]\n[[host]]\n").replacen("robots = 9", "robots = 2", 1), "`host` names 3 hosts for 2 robots"),
        ("an unknown cpu", EXAMPLE.replacen("cpus = [1]", "cpus = [4096]", 1), "`host[1].cpus` names CPU 4096, but this machine lets covey use"),
        ("loss above 100%", EXAMPLE.replacen("latency_p99_ms = 40.0", "loss_pct = 150.0", 1), "`host[2].link_budget.loss_pct` must be a percentage in 0..=100, got 150"),
        ("a zero latency", EXAMPLE.replacen("latency_p99_ms = 50.0", "latency_p99_ms = 0.0", 1), "`link_budget.latency_p99_ms` must be a positive number, got 0"),
        ("a link budget without hosts", with_hosts(""), "`link_budget` needs [[host]] tables"),
        (
            "a rule without hosts",
            without_link_budget(&with_hosts("")).replacen("seed = 47", "seed = 47\nassign = \"region\"", 1),
            "`swarm.assign` needs [[host]] tables",
        ),
        ("hosts without a swarm", mcu_instead_of_budgets(), "`host` needs [budgets]"),
    ];
    for (case, text, expect) in cases {
        let e = load(case, &text).expect_err(case);
        assert!(e.contains(expect) && !e.contains('\n'), "{case}: {e}");
    }
    let e = load("line", &EXAMPLE.replacen("robots = [3, 4, 5]", "robots = \"three\"", 1)).unwrap_err();
    let line = EXAMPLE.lines().position(|l| l == "robots = [3, 4, 5]").unwrap() + 1;
    assert!(e.contains(&format!("line {line}, ")), "{e}");
}

#[test]
fn every_host_key_is_documented() {
    let docs = include_str!("../../../docs/REHEARSAL.md");
    let section = &docs[docs.find("## Across hosts").expect("docs/REHEARSAL.md has the hosts' section")..];
    let full = HostEntry {
        robots: Some(super::manifest_hosts::HostRobots::Count(1)),
        cpus: Some(vec![0]),
        link_budget: Some(LinkBudget { latency_p99_ms: Some(1.0), loss_pct: Some(1.0) }),
    };
    let table = toml::Value::try_from(&full).unwrap();
    let budget = table["link_budget"].as_table().unwrap().clone();
    let keys = table.as_table().unwrap().keys().chain(budget.keys()).cloned().collect::<Vec<_>>();
    assert_eq!(keys.len(), 5, "{keys:?}");
    for key in keys.iter().chain(&["assign".to_string()]) {
        assert!(section.contains(&format!("{key} = ")), "docs/REHEARSAL.md does not show `{key}`");
    }
}

fn row(from: u32, to: u32, p99_ms: f64, lost: u64, delivered: u64) -> LinkRow {
    LinkRow {
        from,
        to,
        sent: delivered + lost,
        delivered,
        lost_in_transit: lost,
        lost,
        loss_ratio: lost as f64 / (delivered + lost) as f64,
        hop_age: Percentiles {
            count: delivered,
            p50_ns: 1_000_000,
            p99_ns: (p99_ms * 1e6) as u64,
            ..Default::default()
        },
        ..Default::default()
    }
}

#[test]
fn every_directed_link_is_judged_against_its_receiving_hosts_budget() {
    let h = load("links", EXAMPLE).unwrap().hosts.unwrap();
    // 0 -> 2 is over host 2's 40 ms, 2 -> 1 lost 2% (the budget: 1%), 1 -> 0 reported nothing.
    let report = LinksReport {
        late_after_ns: 50_000_000,
        links: vec![
            row(0, 1, 45.0, 0, 1000),
            row(0, 2, 45.0, 0, 1000),
            row(1, 2, 12.0, 5, 995),
            row(2, 0, 3.0, 0, 1000),
            row(2, 1, 3.0, 20, 980),
        ],
        neighbour_age: None,
    };
    let checks = checks_of(&h, &report);
    assert_eq!(checks.len(), 12, "latency and loss of 6 directed links");
    let failing: Vec<&str> = checks.iter().filter(|c| !c.ok).map(|c| c.name.as_str()).collect();
    assert_eq!(
        failing,
        ["link-1->0-latency-p99-ms", "link-1->0-loss-pct", "link-2->1-loss-pct", "link-0->2-latency-p99-ms"]
    );
    let get = |name: &str| checks.iter().find(|c| c.name == name).unwrap();
    assert_eq!(get("link-0->1-latency-p99-ms").limit.as_f64(), Some(50.0), "the default budget");
    assert_eq!(get("link-0->2-latency-p99-ms").limit.as_f64(), Some(40.0), "host 2's own");
    assert_eq!(get("link-0->2-latency-p99-ms").measured.as_f64(), Some(45.0));
    assert!((get("link-2->1-loss-pct").measured.as_f64().unwrap() - 2.0).abs() < 1e-9);
    assert!((get("link-1->2-loss-pct").measured.as_f64().unwrap() - 0.5).abs() < 1e-9);
    assert_eq!(get("link-1->0-loss-pct").measured.as_f64(), None, "not measured");
    assert!(get("link-1->0-latency-p99-ms").detail.contains("reported nothing"));
}
