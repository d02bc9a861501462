//! The plugin's own background threads: planning, sampling, route checks, scene builds and edits
//! run on a task pool the plugin owns ([`HosigWorkers`]), never on Bevy's shared pools, so lowering
//! their priority ([`BackgroundPriority`]) leaves the game's own async work alone.
//!
//! On a machine with few cores busy sampling threads compete with the main thread for a core: when
//! the main thread wakes for a frame it can wait several milliseconds in the run queue (the `crowd`
//! benchmark measures this). A nice value alone does not remove the wait on Linux: the scheduler
//! lets the running thread finish its time slice (a few milliseconds) before a thread of any weight
//! that wakes up takes the core. A thread under `SCHED_IDLE` is the exception: any normal thread
//! that wakes takes its core at once.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use bevy::prelude::Resource;
use bevy::tasks::{Task, TaskPool, TaskPoolBuilder};

/// The priority of the plugin's worker threads ([`super::HosigTasksPlugin::background_priority`]).
/// Only the plugin's own threads are lowered, once, when they start. Linux only; elsewhere every
/// choice leaves the threads alone.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum BackgroundPriority {
    /// The threads run at the priority of the thread that made them.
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

/// The task pool that runs the plugin's background work (a resource; the scene and tasks plugins
/// spawn on it), and a count of this app's jobs on it. Pools are made once per process and
/// priority, like Bevy's own pools, so that apps made one after another (tests, tools) do not each
/// start threads.
#[derive(Resource, Clone)]
pub struct HosigWorkers {
    pool: &'static TaskPool,
    priority: BackgroundPriority,
    jobs: Arc<AtomicUsize>,
}

/// Counts a job from its spawn until its future ends or is dropped (a cancelled task).
struct JobGuard(Arc<AtomicUsize>);

impl Drop for JobGuard {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

impl HosigWorkers {
    /// The process's pool for `priority`, made on first use with `threads` threads (later calls
    /// keep the first count). `None` takes Bevy's policy for its async compute pool: a quarter of
    /// the cores, 1 to 4.
    pub fn new(priority: BackgroundPriority, threads: Option<usize>) -> Self {
        static POOLS: Mutex<Vec<(BackgroundPriority, &'static TaskPool)>> = Mutex::new(Vec::new());
        let mut pools = POOLS.lock().unwrap_or_else(|e| e.into_inner());
        let jobs = Arc::new(AtomicUsize::new(0));
        if let Some((_, pool)) = pools.iter().find(|(p, _)| *p == priority) {
            return Self { pool, priority, jobs };
        }
        let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
        let threads = threads.unwrap_or((cores / 4).clamp(1, 4)).max(1);
        let pool: &'static TaskPool = Box::leak(Box::new(
            TaskPoolBuilder::new()
                .num_threads(threads)
                .thread_name(format!("bevy_hosig worker ({priority:?})"))
                .on_thread_spawn(move || lower_current_thread(priority))
                .build(),
        ));
        pools.push((priority, pool));
        Self { pool, priority, jobs }
    }

    /// Runs `job` on the workers; it counts in [`Self::jobs_in_flight`] until it ends or its task
    /// is dropped.
    pub fn spawn<T: Send + 'static>(&self, job: impl Future<Output = T> + Send + 'static) -> Task<T> {
        self.jobs.fetch_add(1, Ordering::Relaxed);
        let guard = JobGuard(Arc::clone(&self.jobs));
        self.pool.spawn(async move {
            let _guard = guard;
            job.await
        })
    }

    /// This app's background jobs not finished yet (0 once every task and scene build is done).
    pub fn jobs_in_flight(&self) -> usize {
        self.jobs.load(Ordering::Relaxed)
    }

    /// Threads of the pool.
    pub fn threads(&self) -> usize {
        self.pool.thread_num()
    }

    /// The priority its threads run at.
    pub fn priority(&self) -> BackgroundPriority {
        self.priority
    }
}

impl Default for HosigWorkers {
    /// Threads at normal priority (what the scene plugin uses without the tasks plugin).
    fn default() -> Self {
        Self::new(BackgroundPriority::Normal, None)
    }
}

/// Lowers the calling thread to `priority` unless it is already that low.
fn lower_current_thread(priority: BackgroundPriority) {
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

        #[test]
        fn the_workers_are_lowered_and_other_threads_are_not() {
            let workers = crate::plugin::HosigWorkers::new(BackgroundPriority::Idle, Some(1));
            let job = workers.spawn(async { unsafe { sched_getscheduler(gettid()) } });
            assert_eq!(bevy::tasks::block_on(job), SCHED_IDLE);
            assert_eq!(workers.jobs_in_flight(), 0, "a finished job is not counted");
            // A pool made for the same priority is the same pool; another priority gets its own.
            let same = crate::plugin::HosigWorkers::new(BackgroundPriority::Idle, None);
            assert!(std::ptr::eq(workers.pool, same.pool));
            let normal = crate::plugin::HosigWorkers::new(BackgroundPriority::Normal, Some(1));
            assert_eq!(bevy::tasks::block_on(normal.spawn(async { unsafe { sched_getscheduler(gettid()) } })), 0);
            // A job dropped before it ran is not counted either.
            let never = normal.spawn(std::future::pending::<()>());
            assert_eq!(normal.jobs_in_flight(), 1);
            drop(never);
            let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
            while normal.jobs_in_flight() != 0 && std::time::Instant::now() < deadline {
                std::thread::yield_now();
            }
            assert_eq!(normal.jobs_in_flight(), 0);
            assert_eq!(unsafe { sched_getscheduler(0) }, 0, "the test's thread is left alone");
        }
    }
}
