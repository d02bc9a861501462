//! The scheduling priority of the threads that run the plugin's background work (planning,
//! sampling, route checks, scene builds and edits on the async compute pool).
//!
//! On a machine with few cores the pool's threads, busy sampling, compete with the main thread for
//! a core: when the main thread wakes for a frame it can wait several milliseconds in the run queue
//! (the `crowd` benchmark measures this). A nice value alone does not remove the wait on Linux: the
//! scheduler lets the running thread finish its time slice (a few milliseconds) before a thread of
//! any weight that wakes up takes the core. A thread under `SCHED_IDLE` is the exception: any
//! normal thread that wakes takes its core at once.

/// How far the plugin lowers the async compute pool threads that run its background work (a resource,
/// set by [`super::HosigTasksPlugin::background_priority`]; the scene plugin's work leaves the threads
/// alone without it).
///
/// A lowered thread stays lowered for the pool's other work: raising a priority back needs
/// privileges. Linux only; elsewhere every choice leaves the threads alone.
#[derive(bevy::prelude::Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum BackgroundPriority {
    /// Leave the pool's threads as they are.
    Normal,
    /// A Unix nice value (1 to 19, clamped): a smaller share of a busy core, but the main thread
    /// still waits up to a time slice for it.
    Nice(i32),
    /// `SCHED_IDLE`: the threads run on cores nothing else wants, and give a core up the moment a
    /// normal thread (the main thread, the render thread) wakes on it. Where the game itself keeps
    /// every core busy, the background work gets almost nothing and segments arrive late: choose
    /// `Nice` there.
    #[default]
    Idle,
}

impl BackgroundPriority {
    /// An order in which a thread only ever moves down (a lowered thread is never raised back).
    fn rank(self) -> i32 {
        match self {
            Self::Normal => 0,
            Self::Nice(n) => n.clamp(0, 19),
            Self::Idle => 20,
        }
    }
}

/// Lowers the calling thread to `priority` unless it is already that low.
pub(crate) fn lower_current_thread(priority: BackgroundPriority) {
    #[cfg(target_os = "linux")]
    linux::lower(priority);
    #[cfg(not(target_os = "linux"))]
    let _ = priority;
}

#[cfg(target_os = "linux")]
mod linux {
    use std::cell::Cell;

    use super::BackgroundPriority;

    thread_local! {
        /// The rank this thread was lowered to (`i32::MAX` after a failure: no retries).
        static LOWERED: Cell<i32> = const { Cell::new(0) };
    }

    const PRIO_PROCESS: i32 = 0;
    const SCHED_IDLE: i32 = 5;

    #[repr(C)]
    struct SchedParam {
        sched_priority: i32,
    }

    unsafe extern "C" {
        fn gettid() -> i32;
        fn setpriority(which: i32, who: u32, prio: i32) -> i32;
        fn sched_setscheduler(pid: i32, policy: i32, param: *const SchedParam) -> i32;
    }

    pub(super) fn lower(priority: BackgroundPriority) {
        let rank = priority.rank();
        LOWERED.with(|lowered| {
            if rank <= lowered.get() {
                return;
            }
            // SAFETY: system calls on the calling thread's own id; the only memory passed is a
            // valid `sched_param` that outlives the call.
            let ok = unsafe {
                match priority {
                    BackgroundPriority::Normal => true,
                    BackgroundPriority::Nice(_) => setpriority(PRIO_PROCESS, gettid() as u32, rank) == 0,
                    BackgroundPriority::Idle => {
                        sched_setscheduler(gettid(), SCHED_IDLE, &SchedParam { sched_priority: 0 }) == 0
                    }
                }
            };
            lowered.set(if ok { rank } else { i32::MAX });
        });
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        unsafe extern "C" {
            fn getpriority(which: i32, who: u32) -> i32;
            fn sched_getscheduler(pid: i32) -> i32;
        }

        #[test]
        fn lowers_only_the_calling_thread_and_never_raises_it() {
            let main = unsafe { getpriority(PRIO_PROCESS, 0) };
            let (nice, policy) = std::thread::spawn(|| {
                lower(BackgroundPriority::Nice(7));
                lower(BackgroundPriority::Nice(3)); // never raised back
                let nice = unsafe { getpriority(PRIO_PROCESS, gettid() as u32) };
                lower(BackgroundPriority::Idle);
                lower(BackgroundPriority::Nice(12)); // below idle is nothing
                (nice, unsafe { sched_getscheduler(gettid()) })
            })
            .join()
            .unwrap();
            assert_eq!(nice, main.max(7));
            assert_eq!(policy, SCHED_IDLE);
            assert_eq!(unsafe { getpriority(PRIO_PROCESS, 0) }, main, "the process keeps its priority");
            assert_eq!(unsafe { sched_getscheduler(0) }, 0, "the calling thread stays SCHED_OTHER");
        }
    }
}
