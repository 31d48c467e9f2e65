//! The whole daemon over real sockets: an operator stops skind's robot program and plays a
//! pendant `.urp` (ur-sim's dashboard `load` and `play`). The runtime state says PLAYING, but the
//! program echoes none of skind's counters: skind must not take it for its own (it would go
//! Active and command an arm that nothing commands), must not upload over it, and must say so in
//! its status. `recover` is the operator's decision: skind's program replaces the `.urp`.

use std::time::Duration;

use skind::control_socket::ControlHandler;
use skind_tools::sim::ursim::{ProgramPhase, dashboard};

use crate::support::daemon::{active_with_hand_driven_box, skind_starts, until_beating};

#[test]
fn a_pendant_program_is_not_taken_for_skinds_and_recover_replaces_it() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (daemon, mut b, ur, _config) = active_with_hand_driven_box(|_| {}).await;
        assert_eq!(skind_starts(&ur), 1);

        // The operator stops skind's program and plays one of their own.
        ur.with_controller(|c| c.stop_program(4.0));
        until_beating(&daemon, &mut b, "faulted", |s| s.state == "faulted").await;
        until_beating(&daemon, &mut b, "the stop seen", |_| ur.with_controller(|c| c.phase == ProgramPhase::None))
            .await;
        let answers =
            ur.with_controller(|c| [dashboard::answer(c, "load /programs/pick.urp").0, dashboard::answer(c, "play").0]);
        assert_eq!(answers, ["Loading program: /programs/pick.urp", "Starting program"]);

        // PLAYING, but not skind's: after two hold watchdog periods (1 s) the status says so.
        let s = until_beating(&daemon, &mut b, "the foreign program seen", |s| s.rtde.foreign_program).await;
        assert_eq!(s.state, "faulted", "{s:?}");
        assert_eq!(s.reason.as_deref(), Some("robot program not playing"), "{s:?}");
        assert!(!s.rtde.program_running, "{s:?}");
        // It stays so, and skind uploads nothing over it (longer than the 2 s between uploads).
        for _ in 0..125 {
            b.beat();
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let s = daemon.handler.status();
        assert_eq!((s.state.as_str(), s.rtde.foreign_program, skind_starts(&ur)), ("faulted", true, 1), "{s:?}");
        assert_eq!(ur.with_controller(|c| c.phase.clone()), ProgramPhase::Pendant, "the pendant program was replaced");

        // The operator hands the arm back.
        let reply = daemon.handler.recover().expect("recover is accepted while Faulted");
        assert!(reply.contains("not skind's"), "{reply}");
        let s = until_beating(&daemon, &mut b, "active again after recover", |s| s.state == "active").await;
        assert!(s.rtde.program_running && !s.rtde.foreign_program, "{s:?}");
        assert_eq!(skind_starts(&ur), 2);
        assert_eq!(ur.with_controller(|c| c.program_name.clone()), "skind_program");
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}
