//! `covey run --hosts 2 --tls` in lockstep: Zenoh between the emulated hosts over TLS with
//! mutual authentication and the run's own certificates (QUIC's TLS 1.3: Zenoh 1.10's TLS-over-TCP
//! link reads and writes one rustls connection from two threads at once and drops its link under
//! load, docs/HOSTS.md) still gives `covey simulate`'s bytes;
//! while the run lasts both bridges are given the run's certificate folder (owner-only, a
//! certificate and key per host), and after it no key of the run is left anywhere.
//!
//! In nextest's `heavy` group (.config/nextest.toml): one run across hosts at a time.

use covey_tests::{
    certificate_folders, processes_matching, spawn_covey, stdout, wait_for, Covey, Reaped, Scratch,
};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Every file under `dir` whose name ends in `.key`.
fn keys_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().filter_map(Result::ok) {
        let p = e.path();
        if p.is_dir() {
            out.extend(keys_under(&p));
        } else if p.extension().is_some_and(|x| x == "key") {
            out.push(p);
        }
    }
    out
}

/// A folder's mode and its files' names and modes.
type Modes = (u32, Vec<(String, u32)>);

/// The folder's mode and its files' names and modes.
fn modes(dir: &Path) -> Modes {
    let mode = |p: &Path| std::fs::metadata(p).map_or(0, |m| m.permissions().mode() & 0o777);
    let mut files: Vec<(String, u32)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .filter_map(Result::ok)
        .map(|e| (e.file_name().to_string_lossy().into_owned(), mode(&e.path())))
        .collect();
    files.sort();
    (mode(dir), files)
}

#[test]
fn lockstep_on_two_hosts_over_tls_gives_the_simulators_bytes_and_leaves_no_key() {
    let dir = Scratch::new("hosts-tls");
    let sim = dir.join("sim");
    Covey::simulate("paper-consensus", &sim).duration(2).succeeds(dir.path());
    let want = std::fs::read(sim.join("trajectory.csv")).expect("simulate wrote trajectory.csv");
    let out = dir.join("tls");
    let out_arg = out.display().to_string();
    let args = [
        "run",
        "--preset",
        "paper-consensus",
        "--duration",
        "2",
        "--mode",
        "lockstep",
        "--hosts",
        "2",
        "--tls",
        "--out",
        &out_arg,
        "--no-figures",
    ];
    let mut guard = Reaped(Some(spawn_covey(&args, dir.path())));
    let run = guard.0.as_mut().expect("just started");
    let pid = run.id();
    // While it runs: the run's folder (0700, its files 0600) and both bridges given it.
    let mut folder: Option<(PathBuf, Modes)> = None;
    let mut bridges_over_tls = Vec::new();
    wait_for("both bridges of the run over TLS", Duration::from_secs(180), || {
        if folder.is_none() {
            if let Some(f) = certificate_folders(pid).first() {
                let seen = modes(f);
                if seen.1.len() == 5 {
                    folder = Some((f.clone(), seen));
                }
            }
        }
        if let Some((f, _)) = &folder {
            let needle = format!("--tls {} ", f.display());
            for p in processes_matching(&needle) {
                let cmd = std::fs::read(format!("/proc/{p}/cmdline")).unwrap_or_default();
                let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
                if cmd.contains(" bridge --spec ") && !bridges_over_tls.contains(&p) {
                    bridges_over_tls.push(p);
                }
            }
        }
        bridges_over_tls.len() == 2 || run.try_wait().ok().flatten().is_some()
    });
    let o = guard.0.take().expect("the run").wait_with_output().expect("the run ends");
    assert!(o.status.success(), "covey {} failed: {}", args.join(" "), String::from_utf8_lossy(&o.stderr));
    let (folder, (folder_mode, files)) = folder.expect("the run made its certificate folder");
    assert_eq!(folder_mode, 0o700, "the certificate folder is owner-only");
    let names: Vec<&str> = files.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["ca.pem", "host-0.key", "host-0.pem", "host-1.key", "host-1.pem"]);
    assert!(files.iter().all(|(_, m)| *m == 0o600), "every certificate file is owner-only: {files:?}");
    assert_eq!(bridges_over_tls.len(), 2, "both bridges were given the run's certificates");
    assert!(stdout(&o).contains("over TLS with mutual authentication"), "{}", stdout(&o));
    assert!(!folder.exists(), "the certificate folder {} is left", folder.display());
    assert!(certificate_folders(pid).is_empty(), "a certificate folder of the run is left");
    assert!(keys_under(&out).is_empty(), "a key is in the outputs: {:?}", keys_under(&out));
    let got = std::fs::read(out.join("trajectory.csv")).expect("the merge wrote trajectory.csv");
    assert!(got == want, "2 hosts over TLS: trajectory.csv differs from covey simulate's");
    assert!(processes_matching(&out_arg).is_empty(), "processes of the run are still alive");
}
