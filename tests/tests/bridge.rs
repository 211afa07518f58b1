//! `covey bridge` between emulated hosts on loopback ports (no namespaces needed): a robot's
//! state published in host 0's iceoryx2 domain reaches a subscriber in host 1's as the same
//! state under the same service; a host that speaks for a robot it does not own is refused and
//! counted; with the run's certificates, a peer without one cannot join, and a host with one can
//! publish only on its own key expression (Zenoh's access control), the ownership check behind it.

use covey_core::{ParamVector, Point, RobotState};
use covey_node::hosts::{Assignment, HostPlan, Network};
use covey_node::links::Links;
use covey_node::scenario::{load_preset, Overrides, Scenario};
use covey_node::transport::RunPrefix;
use covey_tests::*;
use covey_wire::RobotStateSample;
use std::io::Write;
use std::os::unix::fs::PermissionsExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// Forged states carry steps from here (covey_bridge::probe::ROGUE_STEP).
const ROGUE_STEP: u64 = 1_000_000_000;
const NOT_OWNER: &str = "a host spoke for a robot the plan does not give it";

/// Three emulated hosts of the paper's 20 robots (round robin: robot 0 on host 0, robot 1 on
/// host 1, robot 2 on host 2), each with its own prefix and folder; bridges start on demand.
struct Hosts {
    dir: Scratch,
    plan: HostPlan,
    specs: Vec<PathBuf>,
    bridges: Vec<(u32, Child)>,
}

fn free_ports(n: usize) -> Vec<u16> {
    let socks: Vec<std::net::TcpListener> =
        (0..n).map(|_| std::net::TcpListener::bind("127.0.0.1:0").expect("a free port")).collect();
    socks.iter().map(|s| s.local_addr().unwrap().port()).collect()
}

impl Hosts {
    fn new(label: &str) -> Hosts {
        let dir = Scratch::new(label);
        let file = load_preset("paper-basic").unwrap();
        let sc = Scenario::new(file.clone(), Overrides::default()).unwrap();
        let stem = format!("cvy{}x{}{}", std::process::id(), label.len(), monotonic_ns() % 1_000_000);
        let plan = HostPlan::emulated(
            Network::Loopback,
            &Assignment::RoundRobin,
            3,
            &sc.initial_positions,
            &stem,
            &free_ports(3),
        )
        .unwrap();
        let mut specs = Vec::new();
        for h in 0..3u32 {
            let d = dir.join(&format!("host-{h}"));
            std::fs::create_dir_all(&d).unwrap();
            let spec = serde_json::json!({
                "scenario": file, "mode": "realtime", "rate_hz": 50.0,
                "prefix": plan.hosts[h as usize].prefix, "dir": d, "hosts": plan, "host": h,
            });
            let path = d.join("run.json");
            std::fs::write(&path, spec.to_string()).unwrap();
            specs.push(path);
        }
        Hosts { dir, plan, specs, bridges: Vec::new() }
    }

    fn prefix(&self, h: u32) -> RunPrefix {
        RunPrefix::parse(&self.plan.hosts[h as usize].prefix).unwrap()
    }

    fn endpoint(&self, h: u32, tls: bool) -> String {
        let e = &self.plan.hosts[h as usize].listen[0];
        if tls {
            // A secured bridge listens on QUIC (its TLS 1.3) at the plan's address.
            e.replacen("tcp/", "quic/", 1)
        } else {
            e.clone()
        }
    }

    fn certs(&self, name: &str) -> PathBuf {
        let dir = self.dir.join(name);
        let spec = self.specs[0].to_str().unwrap();
        let o = covey(&["bridge-certs", "--spec", spec, "--dir", dir.to_str().unwrap()], self.dir.path());
        assert!(o.status.success(), "bridge-certs: {}", stderr(&o));
        dir
    }

    /// Starts host `h`'s bridge and hands it `go` once it is ready.
    fn start(&mut self, h: u32, extra: &[&str]) {
        let ready = self.specs[h as usize].with_file_name(format!("bridge-{h}.ready"));
        let mut child = Command::new(covey_bin())
            .args(["bridge", "--spec", self.specs[h as usize].to_str().unwrap(), "--host", &h.to_string()])
            .args(extra)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_for("the bridge's ready file", Duration::from_secs(30), || {
            assert!(child.try_wait().unwrap().is_none(), "bridge {h} exited before it was ready");
            ready.exists()
        });
        writeln!(child.stdin.as_mut().unwrap(), "go {}", monotonic_ns()).unwrap();
        self.bridges.push((h, child));
    }

    /// SIGTERMs every bridge, requires a clean exit, and gives host `h`'s counters.
    fn stop_all(&mut self, h: u32) -> serde_json::Value {
        for (_, c) in &mut self.bridges {
            nix::sys::signal::kill(nix::unistd::Pid::from_raw(c.id() as i32), nix::sys::signal::SIGTERM)
                .unwrap();
        }
        for (id, c) in &mut self.bridges {
            let out = c.wait_with_output_ref();
            assert!(out.0.success(), "bridge {id} exited with {:?}: {}", out.0, out.1);
        }
        self.bridges.clear();
        read_json(&self.specs[h as usize].with_file_name(format!("bridge-{h}.json")))
    }

    fn rogue(&self, args: &[&str]) -> serde_json::Value {
        let o = covey(&[&["bridge-probe", "rogue"], args].concat(), self.dir.path());
        assert!(o.status.success(), "rogue: {}", stderr(&o));
        serde_json::from_str(stdout(&o).trim()).unwrap()
    }
}

trait WaitRef {
    fn wait_with_output_ref(&mut self) -> (std::process::ExitStatus, String);
}

impl WaitRef for Child {
    fn wait_with_output_ref(&mut self) -> (std::process::ExitStatus, String) {
        use std::io::Read;
        let status = self.wait().unwrap();
        let mut err = String::new();
        if let Some(mut e) = self.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        (status, err)
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for (_, c) in &mut self.bridges {
            reap(c);
        }
        for h in 0..3 {
            self.prefix(h).remove_resources();
        }
    }
}

fn state(id: u32, step: u64) -> RobotStateSample {
    let mut s = RobotStateSample::new(id, 9);
    s.set_state(&RobotState { position: Point::new(0.3, 0.7), estimate: ParamVector::filled(9, 0.25) });
    s.step = step;
    s.sequence = step;
    s
}

/// Publishes robot 0's states in host 0's domain until host 1's subscriber has one (returned),
/// and checks that no forged state (step >= ROGUE_STEP) ever reached it.
/// Publishes robot 0's states from step `first` on in host 0 until host 1 mirrors one newer than
/// any before (a later call starts past the earlier one's steps: the bridge mirrors only newer
/// states, and the subscriber gets the mirrored service's history at once).
fn carry_robot_0(hosts: &Hosts, first: u64) -> RobotStateSample {
    let here = Links::open(&hosts.prefix(0), 20, "test-robot-0").unwrap();
    let there = Links::open(&hosts.prefix(1), 20, "test-neighbour").unwrap();
    let publisher = here.state_publisher(0).unwrap();
    let sub = there.state_subscriber(0).unwrap();
    let mut got = None;
    for step in first..first + 500 {
        let mut s = state(0, step);
        s.publish_time_ns = monotonic_ns();
        publisher.send_copy(s).unwrap();
        std::thread::sleep(Duration::from_millis(20));
        while let Some(r) = sub.receive().unwrap() {
            assert!(r.payload().step < ROGUE_STEP, "a forged state was mirrored");
            got = Some(*r.payload());
        }
        if got.is_some_and(|g| g.step >= first) && step > first + 20 {
            break;
        }
    }
    got.expect("robot 0's state reached host 1 within 10 s")
}

fn assert_mirrored(got: &RobotStateSample, bridge_pid: u32) {
    let mut want = state(0, got.step);
    want.publish_time_ns = got.publish_time_ns;
    want.pid = bridge_pid;
    assert_eq!(*got, want, "the same state, published by host 1's bridge");
}

fn rejected(counters: &serde_json::Value, why: &str) -> u64 {
    counters["samples_rejected"][why].as_u64().unwrap_or(0)
}

#[test]
fn a_state_crosses_hosts_and_a_host_speaking_for_another_is_refused() {
    let mut hosts = Hosts::new("bridge-plain");
    hosts.start(0, &[]);
    hosts.start(1, &[]);
    let got = carry_robot_0(&hosts, 1);
    assert_mirrored(&got, hosts.bridges[1].1.id());
    let at_1 = hosts.endpoint(1, false);
    // "Host 2" (no certificates: plain TCP admits any peer) speaks for robot 1 (host 1's own)
    // and for robot 0 (host 0's), each on its own key with a header that agrees.
    for robot in ["1", "0"] {
        let r = hosts.rogue(&[
            "--connect",
            &at_1,
            "--as-host",
            "2",
            "--key-host",
            "2",
            "--header-host",
            "2",
            "--robot",
            robot,
            "--count",
            "5",
        ]);
        assert_eq!(r["connected"], true);
    }
    let again = carry_robot_0(&hosts, got.step + 1);
    assert!(again.step < ROGUE_STEP);
    let c = hosts.stop_all(1);
    assert_eq!(c["role"], "bridge");
    assert_eq!(rejected(&c, NOT_OWNER), 10, "{c}");
    assert_eq!(c["links"][2]["refused"], 10);
    assert_eq!(c["links"][2]["delivered"], 0);
    assert!(c["links"][0]["delivered"].as_u64().unwrap() >= 2, "{c}");
    assert_eq!(c["links"][0]["refused"], 0);
    for h in 0..3 {
        hosts.prefix(h).remove_resources();
        assert!(shm_files_with_prefix(hosts.prefix(h).as_str()).is_empty());
    }
}

#[test]
fn with_the_runs_certificates_only_its_hosts_join_and_each_publishes_only_its_own_key() {
    let mut hosts = Hosts::new("bridge-tls");
    let certs = hosts.certs("certs");
    for e in std::fs::read_dir(&certs).unwrap() {
        let mode = e.unwrap().metadata().unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o600);
    }
    let foreign = hosts.certs("foreign");
    let tls = ["--tls", certs.to_str().unwrap()];
    hosts.start(0, &tls);
    hosts.start(1, &tls);
    let got = carry_robot_0(&hosts, 1);
    assert_mirrored(&got, hosts.bridges[1].1.id());
    let at_1 = hosts.endpoint(1, true);
    let forge = |dir: &PathBuf, key: &str, robot: &str| {
        hosts.rogue(&[
            "--connect",
            &at_1,
            "--tls",
            dir.to_str().unwrap(),
            "--as-host",
            "2",
            "--key-host",
            key,
            "--header-host",
            key,
            "--robot",
            robot,
            "--count",
            "5",
        ])
    };
    // Another run's CA: the TLS handshake fails both ways, no link.
    assert_eq!(forge(&foreign, "2", "2")["connected"], false);
    // The run's own host 2 on host 0's key: the link is up, the puts are denied by the ACL (were
    // they let through, the header and the robot agree with the key, and host 1 would mirror them).
    assert_eq!(forge(&certs, "0", "0")["connected"], true);
    // Host 2 on its own key speaking for host 1's robot: through the ACL, refused by ownership.
    assert_eq!(forge(&certs, "2", "1")["connected"], true);
    let again = carry_robot_0(&hosts, got.step + 1);
    assert!(again.step < ROGUE_STEP);
    let c = hosts.stop_all(1);
    assert_eq!(rejected(&c, NOT_OWNER), 5, "{c}");
    let total: u64 = c["samples_rejected"].as_object().unwrap().values().map(|v| v.as_u64().unwrap()).sum();
    assert_eq!(total, 5, "nothing of the forged key reached the bridge: {c}");
    assert_eq!(c["links"][2]["batches"], 5);
    assert!(c["links"][0]["delivered"].as_u64().unwrap() >= 2, "{c}");
}
