//! What Linux says about a process: `/proc` (through the `procfs` crate), and
//! `waitid` for our own children. The one place pushgrasp reads `/proc`.

use procfs::Current as _;
use procfs::process::{ProcState, Process};

fn state(pid: u32) -> Option<Result<ProcState, procfs::ProcError>> {
    let pid = i32::try_from(pid).ok()?;
    let stat = Process::new(pid).ok()?.stat().ok()?;
    Some(stat.state())
}

/// Whether process `pid` is alive: it exists and is neither a zombie nor
/// dead (an exited child that was not reaped yet counts as gone). A state
/// letter this kernel has and `procfs` does not know counts as alive.
pub fn is_alive(pid: u32) -> bool {
    state(pid).is_some_and(|s| !matches!(s, Ok(ProcState::Zombie | ProcState::Dead)))
}

/// Whether this process's child `pid` has not exited, as [`is_alive`] says but without
/// reading `/proc`: one `waitid` that leaves an exited child to be reaped (the warm
/// supervisor takes its processes' status after every run). `false` for a process that
/// is not our child.
pub fn child_running(pid: u32) -> bool {
    use nix::sys::wait::{Id, WaitPidFlag, WaitStatus, waitid};
    let Ok(pid) = i32::try_from(pid) else {
        return false;
    };
    let flags = WaitPidFlag::WEXITED | WaitPidFlag::WNOHANG | WaitPidFlag::WNOWAIT;
    matches!(
        waitid(Id::Pid(nix::unistd::Pid::from_raw(pid)), flags),
        Ok(WaitStatus::StillAlive)
    )
}

/// Whether process `pid` is stopped, by a signal (`T`) or a tracer (`t`).
pub fn is_stopped(pid: u32) -> bool {
    matches!(
        state(pid),
        Some(Ok(ProcState::Stopped | ProcState::Tracing))
    )
}

/// The resident set size of process `pid` in KiB (`VmRSS`), if readable.
pub fn resident_kib(pid: u32) -> Option<u64> {
    let pid = i32::try_from(pid).ok()?;
    Process::new(pid).ok()?.status().ok()?.vmrss
}

/// The 1-, 5- and 15-minute load averages as the kernel prints them
/// (`0.52 0.61 0.70`), if readable.
pub fn load_average() -> Option<String> {
    let load = procfs::LoadAverage::current().ok()?;
    Some(format!(
        "{:.2} {:.2} {:.2}",
        load.one, load.five, load.fifteen
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn this_process_is_alive_and_not_stopped_and_has_a_resident_size() {
        let me = std::process::id();
        assert!(is_alive(me));
        assert!(!is_stopped(me));
        assert!(!child_running(me));
        assert!(resident_kib(me).is_some_and(|kib| kib > 0));
        assert!(load_average().is_some_and(|l| l.split(' ').count() == 3));
    }

    #[test]
    fn a_zombie_counts_as_gone_and_a_stopped_child_as_stopped() {
        use nix::sys::signal::{Signal, kill};
        use nix::sys::wait::{Id, WaitPidFlag, waitid, waitpid};
        use nix::unistd::Pid;
        let mut child = std::process::Command::new("sleep")
            .arg("30")
            .spawn()
            .expect("sleep runs");
        let pid = child.id();
        let nix_pid = Pid::from_raw(pid as i32);
        assert!(is_alive(pid));
        assert!(child_running(pid));
        kill(nix_pid, Signal::SIGSTOP).expect("stop");
        // Wait until the kernel reports the stop (WUNTRACED), then look.
        waitpid(nix_pid, Some(WaitPidFlag::WUNTRACED)).expect("stopped");
        assert!(is_stopped(pid));
        assert!(is_alive(pid));
        assert!(child_running(pid));
        kill(nix_pid, Signal::SIGKILL).expect("kill");
        // Killed but not reaped: a zombie, which is not alive. Wait for the
        // exit without reaping it (WNOWAIT).
        waitid(
            Id::Pid(nix_pid),
            WaitPidFlag::WEXITED | WaitPidFlag::WNOWAIT,
        )
        .expect("exited");
        assert!(!is_alive(pid));
        assert!(!child_running(pid));
        assert!(!is_stopped(pid));
        child.wait().expect("reaped");
        assert!(!is_alive(pid));
    }
}
