//! The hypervisor's share of each CPU during a run: the kernel's steal time
//! (`/proc/stat`, fed by the KVM or Xen paravirtual steal clock), the time a
//! vCPU was ready to run while its host ran something else.
//!
//! A vCPU the host holds for 1 ms runs nothing in that millisecond, whatever
//! its priority: a 5 kHz loop on it misses about five deadlines, more while
//! it catches up. A realtime run reports the steal of its host's CPUs beside
//! its deadline misses, so a lab reading the summary can tell the misses its
//! graph caused from those its machine did. On bare metal the steal is zero.

use std::fmt::Write as _;

/// Steal time of one CPU [ns].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CpuSteal {
    pub cpu: usize,
    pub ns: u64,
}

/// `/proc/stat` counts in clock ticks (`USER_HZ`): the resolution of
/// [`read`] is one tick.
pub fn tick_ns() -> u64 {
    // SAFETY: sysconf reads a constant of the C library.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if hz > 0 {
        1_000_000_000 / hz as u64
    } else {
        10_000_000
    }
}

/// The steal of every CPU in the text of `/proc/stat`, whose `cpuN` lines
/// hold user, nice, system, idle, iowait, irq, softirq, steal, … in
/// `tick_ns` units. A line without a steal column (a kernel before 2.6.11)
/// is left out.
pub fn parse(proc_stat: &str, tick_ns: u64) -> Vec<CpuSteal> {
    proc_stat
        .lines()
        .filter_map(|line| {
            let mut fields = line.split_ascii_whitespace();
            let cpu = fields.next()?.strip_prefix("cpu")?.parse().ok()?;
            let steal: u64 = fields.nth(7)?.parse().ok()?;
            Some(CpuSteal {
                cpu,
                ns: steal.saturating_mul(tick_ns),
            })
        })
        .collect()
}

/// The steal of this host's CPUs so far; `None` where the kernel does not
/// report it (not Linux, no `/proc`).
pub fn read() -> Option<Vec<CpuSteal>> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    let cpus = parse(&text, tick_ns());
    (!cpus.is_empty()).then_some(cpus)
}

/// The steal of each CPU between two readings.
pub fn since(before: &[CpuSteal], after: &[CpuSteal]) -> Vec<CpuSteal> {
    after
        .iter()
        .filter_map(|a| {
            let b = before.iter().find(|b| b.cpu == a.cpu)?;
            Some(CpuSteal {
                cpu: a.cpu,
                ns: a.ns.saturating_sub(b.ns),
            })
        })
        .collect()
}

/// One line for a run's report: each CPU's steal, and the ticks at
/// `rate_hz` it covers as a share of the run's `steps`.
pub fn describe(during: &[CpuSteal], rate_hz: f64, steps: u64) -> String {
    let mut text = format!(
        "host steal during the run (the hypervisor held the vCPU; /proc/stat, {} ms resolution):",
        tick_ns() / 1_000_000
    );
    for s in during {
        let ticks = s.ns as f64 * rate_hz / 1e9;
        let _ = write!(
            text,
            " cpu{} {:.0} ms ≈ {ticks:.0} ticks ({:.3} % of {steps});",
            s.cpu,
            s.ns as f64 / 1e6,
            100.0 * ticks / steps.max(1) as f64
        );
    }
    text.pop();
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `/proc/stat` of a 2-vCPU KVM guest (its first lines).
    const STAT: &str = "cpu  1770 0 918 15263 238 0 47 6 0 0
cpu0 508 0 307 8291 4 0 13 1 0 0
cpu1 1262 0 610 6972 234 0 34 5 0 0
intr 123456 0 9 0
ctxt 987654
";

    #[test]
    fn steal_is_the_eighth_count_of_each_cpu_line_not_the_total() {
        let s = parse(STAT, 10_000_000);
        assert_eq!(
            s,
            vec![
                CpuSteal {
                    cpu: 0,
                    ns: 10_000_000
                },
                CpuSteal {
                    cpu: 1,
                    ns: 50_000_000
                }
            ]
        );
    }

    #[test]
    fn a_kernel_without_the_steal_column_reports_none() {
        assert!(parse("cpu0 508 0 307 8291 4 0 13\nintr 1\n", 10_000_000).is_empty());
        assert!(parse("garbage\ncpuX 1 2 3 4 5 6 7 8\n", 10_000_000).is_empty());
    }

    #[test]
    fn the_steal_of_a_run_is_the_difference_per_cpu() {
        let before = parse(STAT, 10_000_000);
        let after = parse(&STAT.replace("13 1 0 0", "13 5 0 0"), 10_000_000);
        let d = since(&before, &after);
        assert_eq!(
            d[0],
            CpuSteal {
                cpu: 0,
                ns: 40_000_000
            }
        );
        assert_eq!(d[1], CpuSteal { cpu: 1, ns: 0 });
        // 40 ms at 5 kHz is 200 ticks, 0.2 % of a 100 000-step run.
        let line = describe(&d, 5000.0, 100_000);
        assert!(
            line.contains("cpu0 40 ms ≈ 200 ticks (0.200 % of 100000)"),
            "{line}"
        );
        assert!(
            line.ends_with("cpu1 0 ms ≈ 0 ticks (0.000 % of 100000)"),
            "{line}"
        );
    }

    #[test]
    fn this_host_reports_its_cpus() {
        // Linux has had the column since 2.6.11: every CPU the machine has.
        let cpus = read().expect("/proc/stat with steal");
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        assert!(cpus.len() >= n, "{cpus:?} for {n} CPUs");
    }
}
