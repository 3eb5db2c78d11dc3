//! Per-pass GPU timings from timestamp queries, and the process's host memory.

/// GPU time per pass name, in microseconds, in the order passes first ran.
///
/// Steps sharing a name are summed. Present only where the device writes
/// timestamps: asked for ([`AdapterRequest::profile`](super::AdapterRequest::profile))
/// and supported inside compute passes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Profile {
    /// (pass name, µs) pairs.
    pub passes: Vec<(String, f64)>,
}

impl Profile {
    /// Builds a profile from step labels and the `labels.len() + 1` raw ticks
    /// that bracket them, with `period_ns` nanoseconds per tick.
    pub fn from_ticks(labels: &[&str], ticks: &[u64], period_ns: f32) -> Self {
        let mut passes: Vec<(String, f64)> = Vec::new();
        for (i, label) in labels.iter().enumerate() {
            let us = ticks[i + 1].saturating_sub(ticks[i]) as f64 * period_ns as f64 / 1e3;
            match passes.iter_mut().find(|(n, _)| n == label) {
                Some((_, t)) => *t += us,
                None => passes.push((label.to_string(), us)),
            }
        }
        Self { passes }
    }

    /// Total GPU time in microseconds.
    pub fn total_us(&self) -> f64 {
        self.passes.iter().map(|(_, t)| t).sum()
    }
}

/// The process's resident host memory in bytes (`VmRSS`), where the system
/// reports it (Linux `/proc`); `None` elsewhere.
pub fn host_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse::<u64>()
        .ok()?;
    Some(kb * 1024)
}
