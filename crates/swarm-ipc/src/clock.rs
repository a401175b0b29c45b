//! The shared monotonic clock (CLOCK_MONOTONIC, the same in every process of a machine).
//! Used only for timing figures and realtime pacing, never inside the models.

pub use swarm_profile::mono_ns;

/// This thread's CPU time (CLOCK_THREAD_CPUTIME_ID), ns.
pub fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Works the CPU for `us` µs of this thread's CPU time (not wall time: a throttled or
/// preempted thread takes longer): the extra work of `[compute.*] step_cpu_us`.
pub fn burn_cpu(us: f64) {
    let until = thread_cpu_ns() + (us * 1e3) as u64;
    let mut x = 0u64;
    while thread_cpu_ns() < until {
        for k in 0..64u64 {
            x = std::hint::black_box(x.wrapping_mul(6364136223846793005).wrapping_add(k));
        }
    }
    std::hint::black_box(x);
}

#[cfg(test)]
mod tests {
    #[test]
    fn burning_cpu_takes_that_much_cpu_time() {
        let t0 = super::thread_cpu_ns();
        super::burn_cpu(2000.0);
        let spent = super::thread_cpu_ns() - t0;
        assert!(spent >= 2_000_000, "{spent} ns");
    }
}
