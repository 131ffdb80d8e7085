//! The process's resident memory from `/proc/self/status` (Linux): the current resident set
//! (`VmRSS`) and its peak (`VmHWM`), for the memory soak and the pipeline benchmark.

/// Resident memory of this process, KiB.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ResidentMemory {
    /// Current resident set size (`VmRSS`).
    pub rss_kib: u64,
    /// Peak resident set size since start (`VmHWM`).
    pub hwm_kib: u64,
}

/// Reads `/proc/self/status`; `None` where it does not exist (not Linux) or does not parse.
pub fn resident_memory() -> Option<ResidentMemory> {
    let text = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_status(&text)
}

/// The `VmRSS` and `VmHWM` lines of a `/proc/<pid>/status` text.
pub fn parse_status(text: &str) -> Option<ResidentMemory> {
    let field = |name: &str| -> Option<u64> {
        let line = text.lines().find(|l| l.starts_with(name))?;
        line[name.len()..]
            .trim()
            .trim_end_matches("kB")
            .trim()
            .parse()
            .ok()
    };
    Some(ResidentMemory {
        rss_kib: field("VmRSS:")?,
        hwm_kib: field("VmHWM:")?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_proc_status_lines() {
        let text = "Name:\tx\nVmPeak:\t  9999 kB\nVmHWM:\t    2048 kB\nVmRSS:\t    1024 kB\n";
        assert_eq!(
            parse_status(text),
            Some(ResidentMemory {
                rss_kib: 1024,
                hwm_kib: 2048
            })
        );
        assert_eq!(parse_status("VmRSS: x kB\n"), None);
        #[cfg(target_os = "linux")]
        assert!(resident_memory().is_some_and(|m| m.rss_kib > 0 && m.hwm_kib >= m.rss_kib));
    }
}
