//! Whether the replay buffer fits: it grows as episodes arrive, so a capacity beyond the machine's
//! memory would fail hours into a run. Refused at start instead, with the size it needs.

/// The memory this process can still take: the kernel's MemAvailable, or what its cgroup's limit
/// leaves when that is lower (a container).
fn available() -> Option<(u64, &'static str)> {
    let meminfo = std::fs::read_to_string("/proc/meminfo").ok()?;
    let kib: u64 = meminfo
        .lines()
        .find_map(|l| l.strip_prefix("MemAvailable:"))?
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    let mut best = (kib * 1024, "MemAvailable");
    let read = |p: &str| -> Option<u64> { std::fs::read_to_string(p).ok()?.trim().parse().ok() };
    let cgroup = [
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ]
    .iter()
    .find_map(|(limit, usage)| Some(read(limit)?.saturating_sub(read(usage)?)));
    if let Some(left) = cgroup.filter(|&l| l < best.0) {
        best = (left, "the cgroup's memory limit");
    }
    Some(best)
}

/// At most this share of what is available goes to the replay buffer; the rest is the networks,
/// batches and everything else.
const SHARE: f64 = 0.9;

fn fits(needed: u64, available: u64) -> bool {
    needed as f64 <= available as f64 * SHARE
}

pub(crate) fn check_replay_fits(needed: u64, capacity: usize) -> Result<(), crate::Error> {
    let Some((available, limit)) = available() else {
        return Ok(()); // not Linux, or /proc unreadable: nothing to compare with
    };
    if fits(needed, available) {
        return Ok(());
    }
    let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
    Err(crate::Error::ReplayTooLarge {
        capacity,
        needed_gib: gib(needed),
        available_gib: gib(available),
        limit,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_buffer_must_leave_a_tenth_free() {
        assert!(fits(900, 1000));
        assert!(!fits(901, 1000));
        let (avail, _) = available().expect("/proc/meminfo");
        assert!(avail > 0);
        // A trillion transitions of Push (~7 kB per 50-step episode) fit nowhere.
        let err =
            check_replay_fits(7_112 * 20_000_000_000, 1_000_000_000_000).expect_err("too big");
        let text = err.to_string();
        assert!(
            text.contains("replay.capacity = 1000000000000") && text.contains("GiB"),
            "{text}"
        );
    }
}
