//! CPU time and peak resident memory: of a child process (wait4) or of this one (getrusage, /proc).
use std::io;
use std::os::unix::process::ExitStatusExt;
use std::process::{Child, ExitStatus};
use std::time::{Duration, Instant};

/// What a process used.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Usage {
    /// User plus system CPU time, s.
    pub cpu_s: f64,
    /// Peak resident set size (VmHWM), bytes.
    pub peak_rss_bytes: u64,
}

fn cpu_of(r: &libc::rusage) -> f64 {
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
    tv(r.ru_utime) + tv(r.ru_stime)
}

/// Waits for `child` (at most `timeout`, then kills it) and returns its exit status and
/// what it used over its whole life. The child is reaped here: do not `wait` it again.
pub fn wait_with_usage(child: &mut Child, timeout: Duration) -> io::Result<(ExitStatus, Usage)> {
    let pid = child.id() as libc::pid_t;
    let deadline = Instant::now() + timeout;
    let mut killed = false;
    loop {
        let mut status: libc::c_int = 0;
        // SAFETY: an all-zero rusage is a valid value of this plain C struct.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        // SAFETY: wait4 on our own child's pid, with pointers to live locals.
        let rc = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        if rc == pid {
            return Ok((
                ExitStatus::from_raw(status),
                Usage {
                    cpu_s: cpu_of(&usage),
                    // Linux reports ru_maxrss in KiB.
                    peak_rss_bytes: (usage.ru_maxrss.max(0) as u64) * 1024,
                },
            ));
        }
        if rc < 0 {
            let e = io::Error::last_os_error();
            if e.kind() != io::ErrorKind::Interrupted {
                return Err(e);
            }
        }
        if !killed && Instant::now() >= deadline {
            let _ = child.kill();
            killed = true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// CPU time of this process so far, s.
pub fn own_cpu_s() -> f64 {
    // SAFETY: an all-zero rusage is a valid value of this plain C struct.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage fills the struct we pass; RUSAGE_SELF is always valid.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    if rc == 0 {
        cpu_of(&usage)
    } else {
        0.0
    }
}

/// CPU time of the calling thread so far, s: unlike wall time, not lengthened while
/// other work on a shared machine has the core.
pub fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime fills the timespec we pass; the clock id is a constant Linux has.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    if rc == 0 {
        ts.tv_sec as f64 + ts.tv_nsec as f64 / 1e9
    } else {
        0.0
    }
}

/// Peak resident set size of this process (VmHWM in /proc/self/status), bytes.
pub fn own_peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// The 1, 5 and 15 minute load averages, to tell a quiet machine from a busy one.
pub fn load_average() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|v| v.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_that_burns_cpu_and_memory_shows_both() {
        // A real child: the shell allocates ~20 MB in one string and spins for a while.
        let mut child = std::process::Command::new("sh")
            .arg("-c")
            .arg("x=$(head -c 20000000 /dev/zero | tr '\\0' a); i=0; while [ $i -lt 20000 ]; do i=$((i+1)); done")
            .spawn()
            .unwrap();
        let (status, usage) = wait_with_usage(&mut child, Duration::from_secs(60)).unwrap();
        assert!(status.success(), "{status:?}");
        assert!(usage.cpu_s > 0.0, "{usage:?}");
        assert!(usage.peak_rss_bytes > 20_000_000, "{usage:?}");
    }

    #[test]
    fn own_figures_are_there() {
        assert!(own_peak_rss_bytes().unwrap() > 0);
        assert!(own_cpu_s() >= 0.0);
        // A thread that spins for 20 ms of wall time has used CPU time, and no more than that.
        let (c0, t0) = (thread_cpu_s(), Instant::now());
        while t0.elapsed() < Duration::from_millis(20) {
            std::hint::black_box(0u64);
        }
        let used = thread_cpu_s() - c0;
        assert!(
            used > 0.0 && used <= t0.elapsed().as_secs_f64() + 1e-3,
            "{used}"
        );
        assert!(load_average().is_some());
    }
}
