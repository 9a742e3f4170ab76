//! What the real-time thread asks of the operating system: the `CLOCK_MONOTONIC` clock
//! ([`monotonic_ns`]), waits on absolute deadlines ([`sleep_until`]: `clock_nanosleep`
//! with `TIMER_ABSTIME`; [`wait_for`]: optionally a spin on the clock for the last
//! `spin_margin_us`), and timer slack 1 ns, SCHED_FIFO and `mlockall` when the system grants
//! them ([`setup_realtime_thread`]).

use std::sync::atomic::{AtomicBool, Ordering};

/// CLOCK_MONOTONIC now \[ns\].
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes the timespec we pass; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleep until the absolute CLOCK_MONOTONIC time `t_ns` \[ns\] (`clock_nanosleep`, `TIMER_ABSTIME`).
pub fn sleep_until(t_ns: u64) {
    let ts = libc::timespec { tv_sec: (t_ns / 1_000_000_000) as libc::time_t, tv_nsec: (t_ns % 1_000_000_000) as _ };
    loop {
        // SAFETY: a plain system call on a valid timespec; no remainder is needed with TIMER_ABSTIME.
        let r = unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if r != libc::EINTR {
            return;
        }
    }
}

/// Wait for `deadline_ns`: pure sleep when `margin_ns` is 0, else sleep to `margin_ns`
/// before it and spin on the clock. Returns the wake-up time \[ns\].
pub fn wait_for(deadline_ns: u64, margin_ns: u64) -> u64 {
    if margin_ns == 0 {
        sleep_until(deadline_ns);
        return monotonic_ns();
    }
    let now = monotonic_ns();
    if deadline_ns > now + margin_ns {
        sleep_until(deadline_ns - margin_ns);
    }
    loop {
        let now = monotonic_ns();
        if now >= deadline_ns {
            return now;
        }
        std::hint::spin_loop();
    }
}

/// What the operating system granted the real-time thread.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RtGrant {
    /// SCHED_FIFO was granted.
    pub sched_fifo: bool,
    /// mlockall(MCL_CURRENT | MCL_FUTURE) succeeded.
    pub mlockall: bool,
}

static WARNED: AtomicBool = AtomicBool::new(false);

/// Ask for timer slack 1 ns, SCHED_FIFO and locked memory; say once per process what was refused.
pub fn setup_realtime_thread() -> RtGrant {
    // SAFETY: prctl, sched_setscheduler and mlockall take plain values and only change
    // this thread's / process's scheduling and paging attributes.
    let (fifo, mlock) = unsafe {
        libc::prctl(
            libc::PR_SET_TIMERSLACK,
            1 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
            0 as libc::c_ulong,
        );
        let p = libc::sched_param { sched_priority: 50 };
        let fifo = libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) == 0;
        let fifo_err = std::io::Error::last_os_error();
        let mlock = libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) == 0;
        let mlock_err = std::io::Error::last_os_error();
        if (!fifo || !mlock) && !WARNED.swap(true, Ordering::Relaxed) {
            let f = if fifo { "granted".to_string() } else { format!("refused ({fifo_err})") };
            let m = if mlock { "granted".to_string() } else { format!("refused ({mlock_err})") };
            eprintln!(
                "tendon-teleop: control thread runs on without full real-time support: SCHED_FIFO {f}, mlockall {m}"
            );
        }
        (fifo, mlock)
    };
    RtGrant { sched_fifo: fifo, mlockall: mlock }
}
