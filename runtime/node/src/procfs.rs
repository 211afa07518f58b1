//! The one reader of Linux's /proc: the few facts covey takes from it, typed.
//!
//! - a process: [`Stat`] (state, parent, CPU times, start), [`Status`] (`Name: value` fields),
//!   [`Statm`] (memory pages), its descriptors ([`fd_count`], [`descriptors`]), [`cmdline`],
//!   [`SchedStat`] (run and run-queue time, ns), whether it is there ([`exists`], [`alive`]) and
//!   its [`children`];
//! - the machine: [`CpuTimes`] (the `cpu` line of /proc/stat), [`cpu_model`],
//!   [`kernel_release`], [`loadavg`], [`sched_rt_runtime_us`], [`clock_ticks_per_s`].
//!
//! Every reader returns `None` (or nothing) when its file is missing or unreadable, so each caller
//! keeps choosing its own fallback. The parsers take text, so they are tested on fixed samples.
//!
//! Written by hand rather than with the `procfs` crate: covey reads a dozen fields of six files,
//! each a few lines to parse, while the crate would bring rustix, linux-raw-sys, bitflags, hex and
//! procfs-core (plus chrono and flate2 by default) into every process's build on a 2-core machine.

mod machine;

pub use machine::{
    clock_ticks_per_s, cpu_model, cpu_times, kernel_release, loadavg, parse_cpu_model, parse_loadavg,
    sched_rt_runtime_us, CpuTimes,
};
use std::fmt;
use std::path::PathBuf;

/// Which process's folder of /proc to read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Process {
    /// The calling process (`/proc/self`).
    Current,
    /// Another process (or this one) by its id.
    Id(u32),
}

impl From<u32> for Process {
    fn from(pid: u32) -> Self {
        Process::Id(pid)
    }
}

impl fmt::Display for Process {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Process::Current => f.write_str("self"),
            Process::Id(pid) => write!(f, "{pid}"),
        }
    }
}

fn path(p: Process, file: &str) -> PathBuf {
    PathBuf::from(format!("/proc/{p}/{file}"))
}

fn read(p: Process, file: &str) -> Option<String> {
    std::fs::read_to_string(path(p, file)).ok()
}

/// Whether /proc has a folder for `pid` (a zombie, not yet reaped, still has one).
pub fn exists(pid: u32) -> bool {
    path(Process::Id(pid), "").exists()
}

/// Whether process `pid` exists and is not a zombie (a killed child not yet reaped is dead to
/// us). A stat that cannot be parsed counts as alive: only a readable `Z` says dead.
pub fn alive(pid: u32) -> bool {
    read(Process::Id(pid), "stat").is_some_and(|text| Stat::parse(&text).is_none_or(|s| !s.is_zombie()))
}

/// The fields covey uses of /proc/<pid>/stat (proc(5); times in clock ticks, see
/// [`clock_ticks_per_s`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stat {
    /// `R` running, `S` sleeping, `D` disk sleep, `T` stopped, `Z` zombie, ...
    pub state: char,
    pub ppid: u32,
    /// CPU time in user and kernel mode.
    pub utime: u64,
    pub stime: u64,
    /// When the process started, after boot.
    pub start_time: u64,
}

impl Stat {
    /// Parses the text of a stat file. The command name (field 2) is in parentheses and may
    /// itself hold spaces and parentheses, so the fields are counted from its last `)`.
    pub fn parse(text: &str) -> Option<Stat> {
        let (_, rest) = text.rsplit_once(')')?;
        // Fields 3 onwards: rest[0] is field 3 (state), so field n is rest[n - 3].
        let fields: Vec<&str> = rest.split_whitespace().take(20).collect();
        let field = |n: usize| fields.get(n - 3).copied();
        let number = |n: usize| field(n)?.parse::<u64>().ok();
        let mut state = field(3)?.chars();
        let (state, None) = (state.next()?, state.next()) else { return None };
        Some(Stat {
            state,
            ppid: field(4)?.parse().ok()?,
            utime: number(14)?,
            stime: number(15)?,
            start_time: number(22)?,
        })
    }

    pub fn is_zombie(&self) -> bool {
        self.state == 'Z'
    }
}

/// /proc/<pid>/stat of `p`.
pub fn stat(p: impl Into<Process>) -> Option<Stat> {
    Stat::parse(&read(p.into(), "stat")?)
}

/// /proc/<pid>/schedstat: the scheduler's own account of a process, in nanoseconds (stat's CPU
/// times are in clock ticks, 10 ms here, too coarse for a few seconds of a light process).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SchedStat {
    /// Time spent running on a CPU.
    pub run_ns: u64,
    /// Time spent runnable, waiting on a run queue for a CPU.
    pub wait_ns: u64,
    /// Time slices run.
    pub slices: u64,
}

impl SchedStat {
    pub fn parse(text: &str) -> Option<SchedStat> {
        let mut f = text.split_whitespace().map(|v| v.parse::<u64>().ok());
        Some(SchedStat { run_ns: f.next()??, wait_ns: f.next()??, slices: f.next()?? })
    }
}

/// /proc/<pid>/schedstat of `p`: its main thread only (the file is per task).
pub fn schedstat(p: impl Into<Process>) -> Option<SchedStat> {
    SchedStat::parse(&read(p.into(), "schedstat")?)
}

/// The schedstat of every thread of `p` (/proc/<pid>/task/*/schedstat) summed: a robot's
/// record writer and subscription opener run beside its control loop. Threads that end while
/// they are read are left out.
pub fn schedstat_all_threads(p: impl Into<Process>) -> Option<SchedStat> {
    let p = p.into();
    let tasks = std::fs::read_dir(path(p, "task")).ok()?;
    let mut sum = SchedStat { run_ns: 0, wait_ns: 0, slices: 0 };
    for t in tasks.filter_map(Result::ok) {
        let text = std::fs::read_to_string(t.path().join("schedstat")).ok();
        if let Some(s) = text.as_deref().and_then(SchedStat::parse) {
            sum.run_ns += s.run_ns;
            sum.wait_ns += s.wait_ns;
            sum.slices += s.slices;
        }
    }
    Some(sum)
}

/// /proc/<pid>/status: lines of `Name:<tab>value`.
#[derive(Debug, Clone)]
pub struct Status {
    text: String,
}

impl Status {
    pub fn parse(text: impl Into<String>) -> Status {
        Status { text: text.into() }
    }

    /// The value of field `name`, trimmed.
    pub fn field(&self, name: &str) -> Option<&str> {
        self.text.lines().find_map(|l| l.split_once(':').filter(|(k, _)| *k == name).map(|(_, v)| v.trim()))
    }

    /// A field given in kB (`VmHWM`, `VmRSS`, ...), as a number of kB.
    pub fn kb(&self, name: &str) -> Option<u64> {
        self.count(name)
    }

    /// A field that is a plain number (`voluntary_ctxt_switches`, `Threads`), or the number
    /// before its unit.
    pub fn count(&self, name: &str) -> Option<u64> {
        self.field(name)?.split_whitespace().next()?.parse().ok()
    }
}

/// /proc/<pid>/status of `p`.
pub fn status(p: impl Into<Process>) -> Option<Status> {
    read(p.into(), "status").map(Status::parse)
}

/// /proc/<pid>/statm: memory in pages. The cheapest memory figure to read: it takes no lock
/// that the process itself needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Statm {
    pub size: u64,
    pub resident: u64,
    /// Resident pages backed by a file or shared memory.
    pub shared: u64,
}

impl Statm {
    pub fn parse(text: &str) -> Option<Statm> {
        let mut fields = text.split_whitespace().map(|f| f.parse::<u64>().ok());
        Some(Statm { size: fields.next()??, resident: fields.next()??, shared: fields.next()?? })
    }

    /// Resident memory, kB.
    pub fn resident_kb(&self) -> u64 {
        pages_kb(self.resident)
    }

    /// The private part of resident memory (less file and shared-memory pages), kB.
    pub fn private_kb(&self) -> u64 {
        pages_kb(self.resident.saturating_sub(self.shared))
    }
}

fn pages_kb(pages: u64) -> u64 {
    pages * crate::rt::page_size() / 1024
}

/// /proc/<pid>/statm of `p`.
pub fn statm(p: impl Into<Process>) -> Option<Statm> {
    Statm::parse(&read(p.into(), "statm")?)
}

/// How many descriptors `p` has open (for [`Process::Current`], counting the one that reads
/// them).
pub fn fd_count(p: impl Into<Process>) -> Option<u64> {
    std::fs::read_dir(path(p.into(), "fd")).ok().map(|d| d.count() as u64)
}

/// Open descriptors of a process, and how many of them are open on a path that starts with a
/// given prefix.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Descriptors {
    pub open: u64,
    pub matching: u64,
}

/// The descriptors of `p` and how many point at a path starting with `prefix`. Only its
/// descriptor table is read: /proc/<pid>/maps would take the process's memory-map lock and stall
/// it while it maps or unmaps (a robot opening or closing a subscription).
pub fn descriptors(p: impl Into<Process>, prefix: &str) -> Option<Descriptors> {
    let dir = std::fs::read_dir(path(p.into(), "fd")).ok()?;
    let mut d = Descriptors::default();
    for e in dir.filter_map(Result::ok) {
        d.open += 1;
        if std::fs::read_link(e.path()).is_ok_and(|t| t.to_string_lossy().starts_with(prefix)) {
            d.matching += 1;
        }
    }
    Some(d)
}

/// The command line of `p`, its arguments each followed by a space (the NULs of
/// /proc/<pid>/cmdline made spaces, so the last argument too is followed by one).
pub fn cmdline(p: impl Into<Process>) -> Option<String> {
    let bytes = std::fs::read(path(p.into(), "cmdline")).ok()?;
    Some(String::from_utf8_lossy(&bytes).replace('\0', " "))
}

/// The ids of every process /proc lists now (empty if /proc cannot be read).
pub fn pids() -> Vec<u32> {
    let Ok(entries) = std::fs::read_dir("/proc") else { return Vec::new() };
    entries.filter_map(Result::ok).filter_map(|e| e.file_name().to_str()?.parse().ok()).collect()
}

/// The processes whose parent is `pid`.
pub fn children(pid: u32) -> Vec<u32> {
    pids().into_iter().filter(|&child| stat(child).is_some_and(|s| s.ppid == pid)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::process::{Command, Stdio};

    /// A stat line as the kernel writes it, for a command whose name holds `) (` and spaces.
    const STAT: &str = "4242 (covey (x) y) S 17 4242 4242 0 -1 4194560 905 0 0 0 31 7 0 0 20 0 3 0 \
                        123456 25165824 1536 18446744073709551615 1 1 0 0 0 0 0 4096 0 0 0 0 17 1 0 0 0 0 0\n";

    #[test]
    fn stat_fields_are_counted_from_the_last_parenthesis() {
        let s = Stat::parse(STAT).unwrap();
        assert_eq!(s, Stat { state: 'S', ppid: 17, utime: 31, stime: 7, start_time: 123456 });
        assert_eq!(
            SchedStat::parse("1227773 40 1\n"),
            Some(SchedStat { run_ns: 1_227_773, wait_ns: 40, slices: 1 })
        );
        assert_eq!(SchedStat::parse("12 x 1"), None);
        assert!(schedstat(Process::Current).is_some_and(|s| s.run_ns > 0));
        // A second thread that has run 20 ms and is still there: it is in the sum of every
        // thread, not in the main thread's.
        let (spun, done) = (std::sync::mpsc::channel(), std::sync::mpsc::channel::<()>());
        let helper = std::thread::spawn(move || {
            let t = std::time::Instant::now();
            while t.elapsed() < std::time::Duration::from_millis(20) {}
            spun.0.send(()).unwrap();
            let _ = done.1.recv();
        });
        spun.1.recv().unwrap();
        let main = schedstat(Process::Current).unwrap().run_ns;
        let all = schedstat_all_threads(Process::Current).unwrap().run_ns;
        done.0.send(()).unwrap();
        helper.join().unwrap();
        assert!(all >= main + 15_000_000, "main {main} ns, every thread {all} ns");
        assert!(!s.is_zombie());
        assert!(Stat::parse(&STAT.replacen(" S ", " Z ", 1)).unwrap().is_zombie());
        assert_eq!(Stat::parse("4242 covey S 17"), None, "no parenthesis");
        assert_eq!(Stat::parse("4242 (covey) S 17 4242"), None, "cut short");
        assert_eq!(Stat::parse(&STAT.replacen(" S ", " SZ ", 1)), None, "a state is one letter");
    }

    #[test]
    fn this_process_stat_names_its_parent() {
        // (Its state is the main thread's, which a test harness may have asleep: not asserted.)
        let s = stat(Process::Current).unwrap();
        assert_eq!(s.ppid, nix::unistd::getppid().as_raw() as u32);
        let by_id = stat(std::process::id()).unwrap();
        assert_eq!((by_id.ppid, by_id.start_time), (s.ppid, s.start_time));
        assert!(s.start_time > 0 && by_id.utime + by_id.stime >= s.utime + s.stime);
        assert!(alive(std::process::id()) && exists(std::process::id()));
    }

    /// Waits until `pid`'s state is `state`.
    fn wait_for_state(pid: u32, state: char) {
        let until = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while stat(pid).unwrap().state != state {
            assert!(std::time::Instant::now() < until, "{pid} never reached state {state}: {:?}", stat(pid));
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
    }

    #[test]
    fn a_stopped_child_reads_as_stopped_and_a_sleeping_one_as_sleeping() {
        use nix::sys::signal::{kill, Signal};
        let mut child = Command::new("sleep").arg("30").spawn().unwrap();
        let pid = child.id();
        let nix_pid = nix::unistd::Pid::from_raw(pid as i32);
        wait_for_state(pid, 'S');
        kill(nix_pid, Signal::SIGSTOP).unwrap();
        wait_for_state(pid, 'T');
        assert!(alive(pid), "a stopped process is alive");
        kill(nix_pid, Signal::SIGCONT).unwrap();
        wait_for_state(pid, 'S');
        assert_eq!(stat(pid).unwrap().ppid, std::process::id());
        child.kill().unwrap();
        child.wait().unwrap();
    }

    #[test]
    fn a_child_is_listed_and_an_unreaped_one_is_dead_but_still_there() {
        let mut child = Command::new("true").stdout(Stdio::null()).spawn().unwrap();
        let pid = child.id();
        // Until it is reaped, the exited child is a zombie: it has a folder but is not alive.
        wait_for_state(pid, 'Z');
        assert!(stat(pid).unwrap().is_zombie());
        assert!(children(std::process::id()).contains(&pid), "{:?}", children(std::process::id()));
        assert!(exists(pid) && !alive(pid));
        child.wait().unwrap();
        assert!(!exists(pid) && !alive(pid));
        assert!(!children(std::process::id()).contains(&pid));
    }

    #[test]
    fn status_fields_by_exact_name() {
        let s = Status::parse("Name:\tcovey\nVmHWM:\t    5120 kB\nVmHWMx:\t 1 kB\nThreads:\t3\n");
        assert_eq!(s.field("Name"), Some("covey"));
        assert_eq!(s.kb("VmHWM"), Some(5120));
        assert_eq!(s.kb("Threads"), Some(3));
        assert_eq!(s.kb("VmRSS"), None);
        assert_eq!(s.kb("Name"), None);
        let switches = Status::parse("voluntary_ctxt_switches:\t417\nnonvoluntary_ctxt_switches:\t9\n");
        assert_eq!(switches.count("voluntary_ctxt_switches"), Some(417));
        assert_eq!(switches.count("nonvoluntary_ctxt_switches"), Some(9));
        let own = status(Process::Current).unwrap();
        assert!(own.kb("VmHWM").is_some_and(|kb| kb > 0) && own.kb("VmRSS").is_some_and(|kb| kb > 0));
        assert_eq!(own.field("Pid"), Some(std::process::id().to_string().as_str()));
    }

    #[test]
    fn statm_in_pages_and_kb() {
        let m = Statm::parse("5000 1200 200 50 0 900 0\n").unwrap();
        assert_eq!(m, Statm { size: 5000, resident: 1200, shared: 200 });
        let page_kb = crate::rt::page_size() / 1024;
        assert_eq!((m.resident_kb(), m.private_kb()), (1200 * page_kb, 1000 * page_kb));
        assert_eq!(Statm { shared: 2000, ..m }.private_kb(), 0);
        assert_eq!(Statm::parse("5000 x 200"), None);
        let own = statm(Process::Current).unwrap();
        assert!(own.resident > 0 && own.size >= own.resident);
    }

    #[test]
    fn descriptors_count_and_match_by_path() {
        let dir = std::env::temp_dir().join(format!("covey-procfs-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let prefix = dir.join("held").display().to_string();
        let before = descriptors(Process::Current, &prefix).unwrap();
        let held: Vec<_> = (0..3).map(|i| std::fs::File::create(format!("{prefix}-{i}")).unwrap()).collect();
        let during = descriptors(std::process::id(), &prefix).unwrap();
        assert_eq!((before.matching, during.matching), (0, 3));
        // The table also holds the descriptor that lists it.
        assert!(during.open > during.matching, "{during:?}");
        assert!(fd_count(Process::Current).is_some_and(|n| n > 3), "the three held and the listing");
        drop(held);
        std::fs::remove_dir_all(&dir).unwrap();
        assert_eq!(descriptors(Process::Current, &prefix).unwrap().matching, 0);
        assert_eq!(fd_count(u32::MAX), None);
    }

    #[test]
    fn command_lines_end_every_argument_with_a_space() {
        let own = cmdline(Process::Current).unwrap();
        let exe = std::env::args().next().unwrap();
        assert!(own.starts_with(&format!("{exe} ")), "{own}");
        assert!(own.ends_with(' '));
        assert_eq!(cmdline(u32::MAX), None);
        assert!(pids().contains(&std::process::id()));
    }

    #[test]
    fn cpu_times_from_the_cpu_line() {
        let text = "cpu  10 1 20 300 4 0 2 7 0 0\ncpu0 5 0 10 150 2 0 1 3 0 0\nintr 1\n";
        let t = CpuTimes::parse(text).unwrap();
        let want =
            CpuTimes { user: 10, nice: 1, system: 20, idle: 300, iowait: 4, irq: 0, softirq: 2, steal: 7 };
        assert_eq!(t, want);
        assert_eq!(CpuTimes::parse("cpu0 1 2 3 4 5 6 7 8\n"), None, "only the total counts");
        assert_eq!(CpuTimes::parse("cpu  1 2 3 4 5 6 7\n"), None, "a kernel without steal");
        let now = cpu_times().unwrap();
        assert!(now.user + now.system + now.idle > 0);
        assert!(clock_ticks_per_s() > 0.0);
    }

    #[test]
    fn machine_facts_parse_and_read() {
        let cpuinfo = "processor\t: 0\nvendor_id\t: X\nmodel name\t: Some CPU @ 2.00GHz\n\nprocessor\t: 1\n";
        assert_eq!(parse_cpu_model(cpuinfo).as_deref(), Some("Some CPU @ 2.00GHz"));
        assert_eq!(parse_cpu_model("processor\t: 0\nFeatures\t: fp\n"), None);
        assert_eq!(parse_loadavg("0.52 0.58 0.59 2/345 12345\n"), "0.52 0.58 0.59");
        assert_eq!(loadavg().unwrap().split(' ').count(), 3);
        let release = kernel_release().unwrap();
        assert!(!release.is_empty() && !release.ends_with('\n'));
        // Present wherever the kernel has real-time throttling (-1 when it is off).
        if let Some(budget) = sched_rt_runtime_us() {
            assert!(budget.parse::<i64>().is_ok(), "{budget}");
        }
    }
}
