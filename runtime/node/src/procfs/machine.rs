//! The machine's facts from /proc: CPU times, the CPU model, the kernel release, the load
//! average, the real-time throttling budget and the clock tick.

/// The `cpu` line of /proc/stat: time all CPUs spent in each state since boot, clock ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuTimes {
    pub user: u64,
    pub nice: u64,
    pub system: u64,
    pub idle: u64,
    pub iowait: u64,
    pub irq: u64,
    pub softirq: u64,
    /// Time the hypervisor ran other guests while this one wanted the CPU.
    pub steal: u64,
}

impl CpuTimes {
    /// Parses the `cpu` line (all CPUs) of the text of /proc/stat.
    pub fn parse(stat: &str) -> Option<CpuTimes> {
        let line = stat.lines().find(|l| l.starts_with("cpu "))?;
        let mut f = line.split_whitespace().skip(1).map(|v| v.parse::<u64>().ok());
        let mut next = || f.next().flatten();
        Some(CpuTimes {
            user: next()?,
            nice: next()?,
            system: next()?,
            idle: next()?,
            iowait: next()?,
            irq: next()?,
            softirq: next()?,
            steal: next()?,
        })
    }
}

/// The CPU totals of /proc/stat now.
pub fn cpu_times() -> Option<CpuTimes> {
    CpuTimes::parse(&std::fs::read_to_string("/proc/stat").ok()?)
}

/// The clock ticks per second that /proc counts CPU time in (`_SC_CLK_TCK`; 100 if unknown).
#[allow(unsafe_code)]
pub fn clock_ticks_per_s() -> f64 {
    // SAFETY: sysconf reads a constant of the system.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 {
        hz as f64
    } else {
        100.0
    }
}

/// The first `model name` of a /proc/cpuinfo text.
pub fn parse_cpu_model(cpuinfo: &str) -> Option<String> {
    let line = cpuinfo.lines().find(|l| l.starts_with("model name"))?;
    Some(line.split(':').nth(1)?.trim().to_string())
}

/// The CPU's model name, from /proc/cpuinfo (`None` where it has none, as on some ARM kernels).
pub fn cpu_model() -> Option<String> {
    parse_cpu_model(&std::fs::read_to_string("/proc/cpuinfo").ok()?)
}

/// The 1-, 5- and 15-minute load averages of a /proc/loadavg text, as written there.
pub fn parse_loadavg(text: &str) -> String {
    text.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
}

/// The load averages now (see [`parse_loadavg`]).
pub fn loadavg() -> Option<String> {
    std::fs::read_to_string("/proc/loadavg").ok().map(|t| parse_loadavg(&t))
}

fn trimmed(file: &str) -> Option<String> {
    std::fs::read_to_string(file).ok().map(|t| t.trim().to_string())
}

/// The kernel's release (`uname -r`), from /proc/sys/kernel/osrelease.
pub fn kernel_release() -> Option<String> {
    trimmed("/proc/sys/kernel/osrelease")
}

/// The real-time throttling budget as the kernel writes it (microseconds per period, `-1` for
/// none), from /proc/sys/kernel/sched_rt_runtime_us.
pub fn sched_rt_runtime_us() -> Option<String> {
    trimmed("/proc/sys/kernel/sched_rt_runtime_us")
}
