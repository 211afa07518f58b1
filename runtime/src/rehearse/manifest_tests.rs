//! Tests of the manifest's `[process.*]` tables: they hold covey-node's `RtSettings` beside the
//! launcher's two keys, and a bad key is refused on its own line.

use super::manifest::{Manifest, ProcessEntry};
use super::manifest_hosts_tests::load;
use covey_node::rt::{Priority, RtSettings};

const EXAMPLE: &str = include_str!("../../../manifests/rehearsal-20.toml");

#[test]
fn a_process_entry_holds_exactly_the_rt_settings_and_the_launchers_two_keys() {
    let m: Manifest = toml::from_str(EXAMPLE).unwrap();
    let robots = &m.process.robots;
    let rt = RtSettings { cpus: vec![0, 1], priority: Priority::Fifo(20), lock_memory: true };
    assert_eq!((robots.rt(), robots.ready_timeout_s, robots.watchdog_overruns), (rt, Some(30.0), Some(5)));
    // Every table of the shipped manifests, less the launcher's keys, is an RtSettings, and
    // reads as the entry's.
    let manifests = [EXAMPLE, include_str!("../../../manifests/rehearsal-200.toml")];
    for text in manifests {
        let table: toml::Table = toml::from_str(text).unwrap();
        let m: Manifest = toml::from_str(text).unwrap();
        for (name, entry) in [
            ("oracle", &m.process.oracle),
            ("discovery", &m.process.discovery),
            ("robots", &m.process.robots),
        ] {
            let mut t = table["process"][name].as_table().unwrap().clone();
            t.remove("ready_timeout_s");
            t.remove("watchdog_overruns");
            let settings: RtSettings = toml::Value::Table(t).try_into().unwrap();
            assert_eq!(settings, entry.rt(), "{name}");
        }
    }
    // And an RtSettings' keys are the entry's.
    let keys = |v: toml::Value| v.as_table().unwrap().keys().cloned().collect::<Vec<_>>();
    let full = RtSettings { cpus: vec![0], priority: Priority::Nice(1), lock_memory: true };
    let entry =
        ProcessEntry { cpus: vec![0], priority: Priority::Nice(1), lock_memory: true, ..Default::default() };
    assert_eq!(keys(toml::Value::try_from(&full).unwrap()), keys(toml::Value::try_from(&entry).unwrap()));
}

#[test]
fn a_bad_process_key_is_refused_on_its_own_line() {
    let dir = std::env::temp_dir().join(format!("covey-manifest-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (find, replace, expect) in [
        (
            "watchdog_overruns = 5",
            "watchdog_overruns = 5\ncpu = 3",
            "`cpu = 3`: unknown field `cpu`, expected one of `cpus`",
        ),
        (
            "lock_memory = true\nready_timeout_s = 30.0",
            "lock_memory = 1\nready_timeout_s = 30.0",
            "`lock_memory = 1`: invalid type",
        ),
        (
            "priority = { fifo = 20 }",
            "priority = \"urgent\"",
            "`priority = \"urgent\"`: unknown variant `urgent`",
        ),
    ] {
        assert!(EXAMPLE.contains(find), "{find}");
        let path = dir.join("m.toml");
        std::fs::write(&path, EXAMPLE.replacen(find, replace, 1)).unwrap();
        let e = Manifest::load(&path).expect_err(replace).to_string();
        assert!(e.contains(expect) && !e.contains('\n'), "{replace}: {e}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

const HOSTS: &str = include_str!("../../../manifests/rehearsal-hosts.toml");

#[test]
fn the_bridge_and_the_recorder_take_their_own_tables_and_a_hosts_cpus_pin_its_bridge() {
    // Without the tables: the bridge as launched, the recorder by its own rule (None).
    let d = load("rt-plain", EXAMPLE).unwrap();
    assert_eq!(
        (d.launch.settings.bridge.clone(), d.launch.settings.recorder.clone()),
        (RtSettings::default(), None)
    );
    let recorder = EXAMPLE.replacen(
        "[budgets]",
        "[process.recorder]\ncpus = [0]\npriority = { fifo = 40 }\n\n[budgets]",
        1,
    );
    let d = load("rt-recorder", &recorder).unwrap();
    let want = RtSettings { cpus: vec![0], priority: Priority::Fifo(40), lock_memory: false };
    assert_eq!(d.launch.settings.recorder, Some(want));
    // Across hosts (the example's [process.bridge]): its priority and memory, each host's CPUs.
    let d = load("rt-bridge", HOSTS).unwrap();
    assert_eq!(d.launch.settings.bridge.priority, Priority::Fifo(22));
    let hosts = d.hosts.expect("across hosts");
    for (x, cpus) in hosts.hosts.iter().zip([vec![0], vec![1], vec![0, 1]]) {
        let b = &x.launch.settings.bridge;
        assert_eq!((&b.cpus, b.priority, b.lock_memory), (&cpus, Priority::Fifo(22), true), "host {}", x.id);
    }
}

#[test]
fn a_bad_bridge_or_recorder_table_is_refused_on_one_line_naming_the_key() {
    let bridge = "priority = { fifo = 22 }";
    for (label, base, (find, replace), expect) in [
        ("bridge-fifo", HOSTS, (bridge, "priority = { fifo = 100 }"), "`process.bridge.priority`"),
        (
            "bridge-timeout",
            HOSTS,
            (bridge, "ready_timeout_s = 5.0"),
            "unknown field `ready_timeout_s`, expected one of `cpus`, `priority`, `lock_memory`",
        ),
        (
            "recorder-nice",
            EXAMPLE,
            ("[budgets]", "[process.recorder]\npriority = { nice = 30 }\n[budgets]"),
            "`process.recorder.priority`",
        ),
        (
            "recorder-cpu",
            EXAMPLE,
            ("[budgets]", "[process.recorder]\ncpus = [4096]\n[budgets]"),
            "`process.recorder.cpus`",
        ),
        (
            "bridge-alone",
            EXAMPLE,
            ("[budgets]", "[process.bridge]\npriority = { fifo = 5 }\n[budgets]"),
            "`process.bridge` needs [[host]]",
        ),
    ] {
        assert!(base.contains(find), "{label}: {find}");
        let text = base.replacen(find, replace, 1);
        let e = load(&format!("rt-{label}"), &text).expect_err(label);
        assert!(e.contains(expect) && !e.contains('\n'), "{label}: {e}");
    }
}
