//! The RTDE link runs on its own thread ("skind-rtde") at SCHED_FIFO `runtime.link_priority`,
//! pinned to the control thread's core, exchanges with the robot there, and ends with the
//! daemon's stop.

use std::time::Duration;

use skind::control_socket::ControlHandler;
use skind::daemon::link_thread::LINK_THREAD_NAME;
use skind::skin::SkinMode;

use crate::support::daemon::{example_arm_on_ursim, poll_until, start_daemon};

/// The ids of this process's threads named `name`.
fn threads_named(name: &str) -> Vec<String> {
    std::fs::read_dir("/proc/self/task")
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|tid| std::fs::read_to_string(format!("/proc/self/task/{tid}/comm")).is_ok_and(|c| c.trim() == name))
        .collect()
}

/// (rt_priority, policy) of a thread: fields 40 and 41 of its stat (proc(5)).
fn scheduling(tid: &str) -> (u32, u32) {
    let stat = std::fs::read_to_string(format!("/proc/self/task/{tid}/stat")).unwrap();
    // Fields after the command name's closing parenthesis start at field 3.
    let rest: Vec<&str> = stat[stat.rfind(')').unwrap() + 2..].split(' ').collect();
    (rest[40 - 3].parse().unwrap(), rest[41 - 3].parse().unwrap())
}

/// A field of a thread's status file.
fn status_field(tid: &str, key: &str) -> String {
    let status = std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).unwrap();
    let line = status.lines().find(|l| l.starts_with(key)).unwrap();
    line.split_whitespace().nth(1).unwrap().to_string()
}

fn voluntary_switches(tid: &str) -> u64 {
    status_field(tid, "voluntary_ctxt_switches").parse().unwrap()
}

#[test]
fn the_rtde_link_runs_on_its_own_real_time_thread() {
    // Whole: it counts the process's link threads, and another test's daemon would add its own.
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (ur, config) = example_arm_on_ursim(|_| {}).await;
        assert_eq!((config.runtime().link_priority, config.runtime().core), (70, Some(1)));
        let daemon = start_daemon(&config, SkinMode::Data).await;
        let tids = threads_named(LINK_THREAD_NAME);
        assert_eq!(tids.len(), 1, "one link thread");
        match daemon.link_applied.core {
            Some(core) => {
                assert_eq!(core, 1);
                assert_eq!(status_field(&tids[0], "Cpus_allowed_list:"), "1", "on the control thread's core");
            }
            // Pinning refused: a warning says so.
            None => assert!(
                daemon.link_applied.warnings.iter().any(|w| w.contains("sched_setaffinity")),
                "{:?}",
                daemon.link_applied
            ),
        }
        match daemon.link_applied.fifo_priority {
            Some(p) => {
                assert_eq!(p, 70);
                assert_eq!(scheduling(&tids[0]), (70, libc::SCHED_FIFO as u32), "SCHED_FIFO 70");
            }
            // Without CAP_SYS_NICE: SCHED_OTHER, and a warning that says so.
            None => {
                assert!(
                    daemon.link_applied.warnings.iter().any(|w| w.contains("SCHED_OTHER")),
                    "{:?}",
                    daemon.link_applied
                )
            }
        }
        poll_until("the robot program plays", Duration::from_millis(20), || {
            let s = daemon.handler.status();
            if s.rtde.program_running { Ok(()) } else { Err(format!("{:?}", s.rtde)) }
        })
        .await;
        // A healthy link: no lost stream, no failed connect, no error to show.
        let r = daemon.handler.status().rtde;
        assert_eq!((r.stream_losses, r.connect_failures, &r.last_error), (0, 0, &None), "{r:?}");
        // The status report reads each thread's scheduling back from the kernel: it agrees with
        // what the set-up says it achieved (SCHED_FIFO 80 / 70 on core 1 where permitted).
        let threads = daemon.handler.status().threads;
        let thread = |name: &str| threads.iter().find(|t| t.name == name).cloned();
        let link = thread(LINK_THREAD_NAME).expect("the link thread in the status report");
        assert_eq!((link.fifo_priority, link.core), (daemon.link_applied.fifo_priority, daemon.link_applied.core));
        let control = thread("skind-control").expect("the control thread in the status report");
        assert_eq!((control.fifo_priority, control.core), (daemon.rt_applied.fifo_priority, daemon.rt_applied.core));
        if daemon.rt_applied.fifo_priority.is_some() {
            assert_eq!(control.fifo_priority, Some(80));
        }
        // The 500 Hz exchange wakes this thread (no skin: the data-mode daemon is not resting).
        let before = voluntary_switches(&tids[0]);
        tokio::time::sleep(Duration::from_millis(500)).await;
        let wakeups = voluntary_switches(&tids[0]) - before;
        // About 250 at 500 Hz; an idle thread wakes a few times. A tenth leaves room for a
        // loaded machine.
        assert!(wakeups > 25, "the link thread woke {wakeups} times in 0.5 s at 500 Hz");

        let _ = daemon.stop(Duration::from_millis(500)).await;
        assert!(threads_named(LINK_THREAD_NAME).is_empty(), "the link thread ended with the daemon");
        drop(ur);
    });
}
