//! `covey host` takes `covey run --hosts`'s link-fault flags for its own bridge: bad values are
//! refused in one line before anything starts, and on two hosts of one run (loopback ports, the
//! real machines' code path) the faults given to host 1 hit what host 1's bridge receives and
//! nothing of host 0's.
//!
//! In nextest's `heavy` group (.config/nextest.toml): one run across hosts at a time.

use covey_tests::{assert_link_faults_refused, covey, read_json, spawn_covey, Scratch};
use std::path::Path;

fn host_line(h: u32, out: &Path, listen: u16, connect: Option<u16>, extra: &[&str]) -> Vec<String> {
    let mut line: Vec<String> = [
        "host",
        "--preset",
        "paper-consensus",
        "--mode",
        "realtime",
        "--rate-hz",
        "50",
        "--duration",
        "3",
        "--hosts",
        "2",
        "--host",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    line.extend([h.to_string(), "--listen".into(), format!("tcp/127.0.0.1:{listen}")]);
    if let Some(p) = connect {
        line.extend(["--connect".into(), format!("tcp/127.0.0.1:{p}")]);
    }
    line.extend(["--out".into(), out.display().to_string(), "--quiet".into()]);
    line.extend(extra.iter().map(|s| s.to_string()));
    line
}

#[test]
fn bad_link_faults_of_a_host_are_refused_in_one_line() {
    let dir = Scratch::new("host-faults-bad");
    let out = dir.join("h0");
    assert_link_faults_refused(&dir, |extra| covey(&host_line(0, &out, 7999, None, extra), dir.path()));
    assert!(!out.exists(), "nothing was started");
}

/// The states host `h`'s bridge dropped by its fault draws, from host `from`.
fn dropped_by_fault(out: &Path, h: u32, from: u32) -> u64 {
    let c = read_json(&out.join("processes").join(format!("bridge-{h}.json")));
    let links = c["links"].as_array().expect("the bridge's links");
    let l = links.iter().find(|l| l["from"] == from).expect("the link from the other host");
    assert!(l["states"].as_u64().unwrap_or(0) > 0, "host {h} heard host {from}: {l}");
    l["dropped_fault"].as_u64().expect("dropped_fault")
}

#[test]
fn a_hosts_link_faults_hit_what_its_own_bridge_receives() {
    let dir = Scratch::new("host-faults");
    let ports: Vec<u16> = (0..2)
        .map(|_| std::net::TcpListener::bind("127.0.0.1:0").unwrap())
        .collect::<Vec<_>>()
        .iter()
        .map(|l| l.local_addr().unwrap().port())
        .collect();
    let (out0, out1) = (dir.join("h0"), dir.join("h1"));
    let h0 = spawn_covey(&host_line(0, &out0, ports[0], Some(ports[1]), &[]), dir.path());
    let faults = ["--loss", "0.3", "--link-seed", "7"];
    let h1 = spawn_covey(&host_line(1, &out1, ports[1], None, &faults), dir.path());
    let o1 = h1.wait_with_output().expect("host 1 ends");
    let o0 = h0.wait_with_output().expect("host 0 ends");
    for (h, o) in [(0, &o0), (1, &o1)] {
        assert!(o.status.success(), "host {h} failed: {}", String::from_utf8_lossy(&o.stderr));
    }
    let (into_0, into_1) = (dropped_by_fault(&out0, 0, 1), dropped_by_fault(&out1, 1, 0));
    assert_eq!(into_0, 0, "host 0 was given no faults");
    assert!(into_1 > 0, "host 1's bridge dropped nothing of what it received");
}
