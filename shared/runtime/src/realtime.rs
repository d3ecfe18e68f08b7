//! Realtime scheduling for the processes of the 1 kHz loop (the bridge, the shaper, the
//! supervisor): `SCHED_FIFO` at `[runtime] realtime_priority` for every thread of the process,
//! and its memory locked (`mlockall(MCL_CURRENT | MCL_FUTURE)`), as libfranka does for its
//! control thread. Asked for in realtime runs only ([`crate::start_loop`]); where the system
//! refuses, the process says so once ([`Grant::log`]) and runs on at normal priority.

use std::fmt;

use serde::{Deserialize, Serialize};

/// `[runtime] realtime_priority` when the config does not set it: above the interrupt threads
/// of a `PREEMPT_RT` kernel (50) and below the kernel's own watchdog and migration threads
/// (99); libfranka gives its control thread 99.
pub const DEFAULT_PRIORITY: i64 = 80;

/// The highest `SCHED_FIFO` priority on Linux.
pub const MAX_PRIORITY: i64 = 99;

/// What a process logs when everything was granted (`unstuck bench loop` looks for it).
pub const GRANTED_LOG: &str = "realtime priority granted";

/// What a process logs when something was refused.
pub const REFUSED_LOG: &str = "realtime priority refused";

/// `[runtime]`: how the processes of the 1 kHz loop (bridge, shaper, supervisor) run in a
/// realtime run. Lockstep runs do not use it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RuntimeSection {
    /// `SCHED_FIFO` priority (1–99) of the bridge, shaper and supervisor in a realtime run,
    /// with their memory locked; 0 turns it off (normal scheduling, nothing locked).
    pub realtime_priority: i64,
}

impl Default for RuntimeSection {
    fn default() -> Self {
        RuntimeSection {
            realtime_priority: DEFAULT_PRIORITY,
        }
    }
}

impl RuntimeSection {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), String> {
        if !(0..=MAX_PRIORITY).contains(&self.realtime_priority) {
            return Err(format!(
                "realtime_priority = {} is outside [0, {MAX_PRIORITY}] (1-{MAX_PRIORITY}: the \
                 SCHED_FIFO priority; 0: off)",
                self.realtime_priority
            ));
        }
        Ok(())
    }

    /// The priority to ask for, `None` when off.
    pub fn priority(&self) -> Option<u8> {
        u8::try_from(self.realtime_priority)
            .ok()
            .filter(|p| (1..=MAX_PRIORITY as u8).contains(p))
    }
}

/// One thing the system refused, with its error.
#[derive(Debug)]
pub struct Refusal {
    /// What was asked (`SCHED_FIFO 80`, `mlockall`).
    pub what: String,
    /// Why not (the OS error, or the limit that stood in the way).
    pub why: String,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.what, self.why)
    }
}

/// What [`request`] got.
#[derive(Debug)]
pub struct Grant {
    /// The priority asked for.
    pub priority: u8,
    /// `SCHED_FIFO` for every thread of the process.
    pub scheduler: Result<(), Refusal>,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)`.
    pub memory: Result<(), Refusal>,
}

impl Grant {
    /// Both granted.
    pub fn granted(&self) -> bool {
        self.scheduler.is_ok() && self.memory.is_ok()
    }

    /// The refusals, `; `-separated (empty when granted).
    pub fn refusals(&self) -> String {
        [&self.scheduler, &self.memory]
            .into_iter()
            .filter_map(|r| r.as_ref().err().map(ToString::to_string))
            .collect::<Vec<_>>()
            .join("; ")
    }

    /// One log line: `info` when granted, else one `warn` that names what was refused, how to
    /// grant it and how to turn it off.
    pub fn log(&self) {
        if self.granted() {
            tracing::info!(
                priority = self.priority,
                "{GRANTED_LOG}: SCHED_FIFO {}, memory locked",
                self.priority
            );
        } else {
            let kept = match (&self.scheduler, &self.memory) {
                (Ok(()), _) => format!(" (SCHED_FIFO {} granted)", self.priority),
                (_, Ok(())) => " (memory locked)".to_string(),
                _ => String::new(),
            };
            tracing::warn!(
                priority = self.priority,
                "{REFUSED_LOG}: {}{kept}; this process runs on without it and may miss \
                 deadlines when the machine is busy. To grant it: run as root, or give the \
                 binary CAP_SYS_NICE and CAP_IPC_LOCK (setcap cap_sys_nice,cap_ipc_lock=ep), or \
                 raise the limits (`ulimit -r {} -l unlimited`; `rtprio {}` and `memlock \
                 unlimited` in /etc/security/limits.conf; in a container --cap-add SYS_NICE \
                 --ulimit rtprio={}). To turn it off: [runtime] realtime_priority = 0 (unstuck run \
                 --no-realtime-priority)",
                self.refusals(),
                self.priority,
                self.priority,
                self.priority,
            );
        }
    }
}

/// Asks for `SCHED_FIFO` at `priority` (1–99) for every thread of this process (threads made
/// later inherit it) and for all its memory to stay locked. Never fails: what the system
/// refused is in the [`Grant`].
pub fn request(priority: u8) -> Grant {
    let scheduler = if (1..=MAX_PRIORITY as u8).contains(&priority) {
        sys::fifo_all_threads(i32::from(priority)).map_err(|why| Refusal {
            what: format!("SCHED_FIFO {priority}"),
            why,
        })
    } else {
        Err(Refusal {
            what: format!("SCHED_FIFO {priority}"),
            why: format!("the priority must be in [1, {MAX_PRIORITY}]"),
        })
    };
    let memory = sys::lock_all_memory().map_err(|why| Refusal {
        what: "mlockall(MCL_CURRENT | MCL_FUTURE)".into(),
        why,
    });
    Grant {
        priority,
        scheduler,
        memory,
    }
}

/// The scheduling policy and priority of the calling thread (`SCHED_FIFO` is 1), for tests
/// and reports.
pub fn current_policy() -> (i32, i32) {
    sys::current_policy()
}

/// Whether the calling process's effective capabilities include `cap` (a `CAP_*` number),
/// from `/proc/self/status`.
fn has_capability(cap: u32) -> bool {
    let Ok(status) = std::fs::read_to_string("/proc/self/status") else {
        return false;
    };
    status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|hex| u64::from_str_radix(hex.trim(), 16).ok())
        .is_some_and(|mask| mask & (1u64 << cap) != 0)
}

/// The system calls, the only `unsafe` of the runtime.
#[allow(unsafe_code)]
mod sys {
    use super::has_capability;

    /// `CAP_IPC_LOCK`: locked memory beyond `RLIMIT_MEMLOCK`.
    const CAP_IPC_LOCK: u32 = 14;
    /// `CAP_SYS_NICE`: realtime priorities beyond `RLIMIT_RTPRIO`.
    const CAP_SYS_NICE: u32 = 23;

    fn rlimit(resource: libc::__rlimit_resource_t) -> Option<u64> {
        let mut r = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        // SAFETY: getrlimit writes one rlimit into the struct it is given.
        let rc = unsafe { libc::getrlimit(resource, &mut r) };
        (rc == 0).then_some(r.rlim_cur)
    }

    fn describe(e: std::io::Error) -> String {
        let name = match e.raw_os_error() {
            Some(libc::EPERM) => " (EPERM)",
            Some(libc::EINVAL) => " (EINVAL)",
            Some(libc::ENOMEM) => " (ENOMEM)",
            Some(libc::EAGAIN) => " (EAGAIN)",
            _ => "",
        };
        // "Operation not permitted (os error 1)" → "Operation not permitted (EPERM)".
        let text = e.to_string();
        let text = text
            .split(" (os error")
            .next()
            .unwrap_or_default()
            .to_string();
        format!("{text}{name}")
    }

    pub(super) fn fifo_all_threads(priority: i32) -> Result<(), String> {
        let param = libc::sched_param {
            sched_priority: priority,
        };
        let mut tids: Vec<i32> = std::fs::read_dir("/proc/self/task")
            .map(|d| {
                d.filter_map(|e| e.ok()?.file_name().to_str()?.parse().ok())
                    .collect()
            })
            .unwrap_or_default();
        // The calling thread first (0 is it): a refusal then leaves every thread as it was.
        tids.insert(0, 0);
        for (i, tid) in tids.into_iter().enumerate() {
            // SAFETY: sched_setscheduler reads the sched_param it is given; a tid is a number.
            let rc = unsafe { libc::sched_setscheduler(tid, libc::SCHED_FIFO, &param) };
            if rc != 0 {
                let e = std::io::Error::last_os_error();
                if i > 0 && e.raw_os_error() == Some(libc::ESRCH) {
                    continue; // a thread that ended meanwhile
                }
                let mut why = describe(e);
                if i == 0 && !has_capability(CAP_SYS_NICE) {
                    let limit = rlimit(libc::RLIMIT_RTPRIO).unwrap_or(0);
                    why.push_str(&format!(
                        ": no CAP_SYS_NICE and RLIMIT_RTPRIO is {limit} (< {priority})"
                    ));
                } else if i == 0 {
                    why.push_str(
                        ": CAP_SYS_NICE is there, so the realtime bandwidth of this cgroup \
                         (cpu.rt_runtime_us) is likely 0",
                    );
                }
                return Err(why);
            }
        }
        Ok(())
    }

    pub(super) fn lock_all_memory() -> Result<(), String> {
        // With MCL_FUTURE every later mapping counts against RLIMIT_MEMLOCK: with a finite one
        // and no CAP_IPC_LOCK, a later allocation (a shared-memory port, a thread's stack)
        // would fail instead. Not asked then.
        let limit = rlimit(libc::RLIMIT_MEMLOCK);
        if limit != Some(libc::RLIM_INFINITY) && !has_capability(CAP_IPC_LOCK) {
            let kib = limit.unwrap_or(0) / 1024;
            return Err(format!(
                "not asked: no CAP_IPC_LOCK and RLIMIT_MEMLOCK is {kib} KiB (not unlimited), so \
                 later allocations could fail"
            ));
        }
        // SAFETY: mlockall takes flags only.
        let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
        if rc != 0 {
            return Err(describe(std::io::Error::last_os_error()));
        }
        Ok(())
    }

    pub(super) fn current_policy() -> (i32, i32) {
        let mut param = libc::sched_param { sched_priority: 0 };
        // SAFETY: both calls act on the calling thread; sched_getparam writes one sched_param.
        let policy = unsafe { libc::sched_getscheduler(0) };
        let _ = unsafe { libc::sched_getparam(0, &mut param) };
        (policy, param.sched_priority)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ConfigFile;

    #[test]
    fn the_section_parses_and_is_checked() {
        let f = ConfigFile::parse("[runtime]\nrealtime_priority = 42\n", None).expect("parses");
        let r: RuntimeSection = f.section("runtime").expect("section");
        assert_eq!(r.realtime_priority, 42);
        assert_eq!(r.priority(), Some(42));
        let d: RuntimeSection = ConfigFile::default().section("runtime").expect("default");
        assert_eq!(d.realtime_priority, DEFAULT_PRIORITY);
        assert!(d.validate().is_ok());
        let off = RuntimeSection {
            realtime_priority: 0,
        };
        assert!(off.validate().is_ok());
        assert_eq!(off.priority(), None);
        for bad in [-1, 100, 1000] {
            let e = RuntimeSection {
                realtime_priority: bad,
            }
            .validate()
            .unwrap_err();
            assert_eq!(
                e,
                format!(
                    "realtime_priority = {bad} is outside [0, 99] (1-99: the SCHED_FIFO \
                     priority; 0: off)"
                )
            );
        }
        let f = ConfigFile::parse("[runtime]\nrealtime_prio = 1\n", None).expect("top level");
        let e = f.section::<RuntimeSection>("runtime").unwrap_err();
        assert!(
            e.to_string()
                .contains("[runtime] unknown field `realtime_prio`"),
            "{e}"
        );
        let f = ConfigFile::parse("[runtime]\nrealtime_priority = true\n", None).expect("toml");
        assert!(f.section::<RuntimeSection>("runtime").is_err());
    }

    #[test]
    fn an_invalid_priority_is_refused_without_a_system_call() {
        let g = request(0);
        assert!(!g.granted());
        let e = g.scheduler.as_ref().unwrap_err();
        assert_eq!(
            e.to_string(),
            "SCHED_FIFO 0: the priority must be in [1, 99]"
        );
        assert!(
            g.refusals().starts_with("SCHED_FIFO 0: "),
            "{}",
            g.refusals()
        );
    }

    /// Set by the tests below for the copy of this test binary they start.
    const CHILD_ENV: &str = "UNSTUCK_REALTIME_TEST_CHILD";

    /// In a copy of this test binary started by the tests below: asks for priority 7, prints
    /// the outcome and the thread's policy. Does nothing in a normal test run.
    #[test]
    fn child_requests_priority() {
        if std::env::var_os(CHILD_ENV).is_none() {
            return;
        }
        let before = current_policy();
        let g = request(7);
        let after = current_policy();
        // A thread made after the grant inherits the policy.
        let thread = std::thread::spawn(current_policy).join().expect("thread");
        println!(
            "CHILD granted={} sched_ok={} mem_ok={} before={before:?} after={after:?} \
             thread={thread:?} refusals={}",
            g.granted(),
            g.scheduler.is_ok(),
            g.memory.is_ok(),
            g.refusals()
        );
    }

    /// Runs [`child_requests_priority`] in a new process (the grant changes the whole
    /// process), as user `uid` when given; its `CHILD …` line.
    fn child(uid: Option<u32>) -> Option<String> {
        use std::os::unix::process::CommandExt;
        let exe = std::env::current_exe().expect("test binary");
        let mut cmd = std::process::Command::new(exe);
        cmd.args([
            "--exact",
            "realtime::tests::child_requests_priority",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, "1");
        if let Some(uid) = uid {
            cmd.uid(uid).gid(uid);
        }
        let out = cmd.output().ok()?;
        let text = String::from_utf8_lossy(&out.stdout).to_string();
        // The harness prints `test … ... ` before the test's own output, on the same line.
        text.lines()
            .find_map(|l| l.find("CHILD ").map(|i| l[i..].to_string()))
    }

    fn is_root() -> bool {
        std::fs::read_to_string("/proc/self/status").is_ok_and(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("Uid:"))
                .and_then(|u| u.split_whitespace().nth(1).map(|e| e == "0"))
                .unwrap_or(false)
        })
    }

    #[test]
    fn granted_where_the_system_allows_it() {
        let line = child(None).expect("the child reports");
        if has_capability(23) && has_capability(14) {
            // Root here (CAP_SYS_NICE, CAP_IPC_LOCK): both granted, the thread and the ones
            // made later run SCHED_FIFO 7 (policy 1).
            assert!(line.contains("granted=true"), "{line}");
            assert!(line.contains("after=(1, 7)"), "{line}");
            assert!(line.contains("thread=(1, 7)"), "{line}");
            assert!(line.contains("before=(0, 0)"), "{line}");
        } else {
            // Elsewhere either may be refused, each with its reason.
            assert!(
                line.contains("granted=true")
                    || line.contains("refusals=SCHED_FIFO 7: ")
                    || line.contains("refusals=mlockall"),
                "{line}"
            );
        }
    }

    #[test]
    fn refused_for_an_unprivileged_user() {
        // As root, a copy running as `nobody` (no capabilities, RLIMIT_RTPRIO 0 unless this
        // machine raises it, RLIMIT_MEMLOCK finite) is refused both, each with its reason,
        // and keeps its normal policy.
        if !is_root() {
            return;
        }
        let Some(line) = child(Some(65534)) else {
            // `nobody` cannot run the test binary here (its directory is not readable).
            return;
        };
        if rlimit_rtprio() == 0 {
            assert!(line.contains("sched_ok=false"), "{line}");
            assert!(line.contains("after=(0, 0)"), "{line}");
            assert!(
                line.contains(
                    "SCHED_FIFO 7: Operation not permitted (EPERM): no \
                               CAP_SYS_NICE and RLIMIT_RTPRIO is 0 (< 7)"
                ),
                "{line}"
            );
        }
        assert!(line.contains("granted=false"), "{line}");
    }

    fn rlimit_rtprio() -> u64 {
        let s = std::fs::read_to_string("/proc/self/limits").unwrap_or_default();
        s.lines()
            .find(|l| l.starts_with("Max realtime priority"))
            .and_then(|l| l.split_whitespace().nth(3)?.parse().ok())
            .unwrap_or(0)
    }
}
