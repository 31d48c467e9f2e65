//! The whole daemon over real sockets with `recovery = "manual"`: a box falls silent and the
//! supervisor faults. A `recover` while the box is still silent is refused with the failing check
//! (it used to be answered "requested" and then dropped, so the operator waited for an arm that
//! would never resume). Once the box is back the daemon stays Faulted and says what it waits
//! for; the next `recover` ends the fault.

use std::time::{Duration, Instant};

use skind::control_socket::{ControlHandler, StatusReport};
use skind::daemon::Daemon;
use skind::pipeline::Recovery;

use crate::support::daemon::{HandBox, active_with_hand_driven_box, poll_until};

/// Every 20 ms (a heartbeat first when `beat`) until `done` holds; returns the status.
async fn until(
    daemon: &Daemon,
    b: &mut HandBox,
    beat: bool,
    what: &str,
    done: impl Fn(&StatusReport) -> bool,
) -> StatusReport {
    poll_until(what, Duration::from_millis(20), || {
        if beat {
            b.beat();
        }
        let s = daemon.handler.status();
        if done(&s) { Ok(s) } else { Err(format!("{} {:?}", s.state, s.reason)) }
    })
    .await
}

#[test]
fn a_recover_while_the_cause_is_present_is_refused_and_the_cleared_fault_says_what_it_waits_for() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (daemon, mut b, ur, _config) = active_with_hand_driven_box(|c| {
            *c = c.with_edits(|f| f.runtime.recovery = Recovery::Manual).expect("a valid edit")
        })
        .await;

        // The box falls silent.
        let s = until(&daemon, &mut b, false, "faulted", |s| s.state == "faulted").await;
        assert_eq!(s.reason.as_deref(), Some("missed heartbeats (box 1)"), "{s:?}");
        let refused = daemon.handler.recover().expect_err("a recover while the box is silent is refused");
        assert!(
            refused.contains("refused") && refused.contains("missed heartbeats (box 1)"),
            "the refusal names the failing check: {refused}"
        );

        // The box is back: still Faulted (nothing kept the refused request), and the status says why.
        let s = until(&daemon, &mut b, true, "the cause cleared", |s| {
            s.reason.as_deref() != Some("missed heartbeats (box 1)")
        })
        .await;
        assert_eq!(s.state, "faulted", "{s:?}");
        assert_eq!(s.reason.as_deref(), Some("missed heartbeats; cleared, waiting for `skinctl recover`"), "{s:?}");
        let t0 = Instant::now();
        let s = until(&daemon, &mut b, true, "1 s", |_| t0.elapsed() > Duration::from_secs(1)).await;
        assert_eq!(s.state, "faulted", "the arm must not resume without the operator: {s:?}");

        let reply = daemon.handler.recover().expect("recover once every check passes");
        assert!(reply.contains("every check passes"), "{reply}");
        until(&daemon, &mut b, true, "active after recover", |s| s.state == "active").await;
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}
