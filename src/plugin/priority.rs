//! The scheduling priority of the threads that run the plugin's background work (planning,
//! sampling, route checks, scene builds on the async compute pool).
//!
//! On a machine with few cores the pool's threads, busy sampling, compete with the main thread for
//! a core: when the main thread wakes for a frame it can wait several milliseconds in the run queue
//! (the `crowd` benchmark measures this). Lowered below it, they give way as soon as it is runnable.

/// Lowers the calling thread's scheduling priority to the Unix nice value `nice` (0 normal, 19 the
/// lowest; clamped) unless it is already that low. Linux only (a thread's nice value is its own
/// there); elsewhere nothing. A lowered thread stays lowered: raising a priority back needs
/// privileges, so the pool's threads run any other work at that priority too.
pub(crate) fn lower_current_thread(nice: i32) {
    #[cfg(target_os = "linux")]
    linux::lower(nice);
    #[cfg(not(target_os = "linux"))]
    let _ = nice;
}

#[cfg(target_os = "linux")]
mod linux {
    use std::cell::Cell;

    thread_local! {
        /// The nice value this thread was lowered to (`i32::MAX` after a failure: no retries).
        static LOWERED: Cell<i32> = const { Cell::new(0) };
    }

    const PRIO_PROCESS: i32 = 0;

    unsafe extern "C" {
        fn gettid() -> i32;
        fn setpriority(which: i32, who: u32, prio: i32) -> i32;
    }

    pub(super) fn lower(nice: i32) {
        let nice = nice.clamp(0, 19);
        LOWERED.with(|lowered| {
            if nice <= lowered.get() {
                return;
            }
            // SAFETY: two system calls on the calling thread's own id; no memory is passed.
            let ok = unsafe { setpriority(PRIO_PROCESS, gettid() as u32, nice) } == 0;
            lowered.set(if ok { nice } else { i32::MAX });
        });
    }

    #[cfg(test)]
    mod tests {
        unsafe extern "C" {
            fn getpriority(which: i32, who: u32) -> i32;
        }

        #[test]
        fn lowers_only_the_calling_thread() {
            let main = unsafe { getpriority(super::PRIO_PROCESS, 0) };
            let got = std::thread::spawn(|| {
                super::lower(7);
                super::lower(3); // never raised back
                unsafe { getpriority(super::PRIO_PROCESS, super::gettid() as u32) }
            })
            .join()
            .unwrap();
            assert_eq!(got, main.max(7));
            assert_eq!(unsafe { getpriority(super::PRIO_PROCESS, 0) }, main, "the process keeps its priority");
        }
    }
}
