//! Event mode over real sockets: the frame that carried a release is lost on the way. Send-on-delta
//! sends nothing more for a cell that stays released, so without help the daemon would go on
//! seeing the touch (a phantom push that keeps the arm moving). The ingress sees the sequence gap
//! and asks the box for a KEYFRAME; the snapshot ends the touch. And a touch held while the
//! daemon (re)starts, which a box already in event mode sends nothing for, is felt from the
//! snapshot the daemon asks for once the box took the mode.

use std::time::Duration;

use skin_protocol::{CellSample, Event, EventMask, KeyframeEntry, Modality, Record};
use skind::control_socket::{ControlHandler, StatusReport};
use skind::daemon::Daemon;
use skind::skin::SkinMode;

use crate::support::daemon::{HandBox, arm_with_hand_driven_box, poll_until, start_daemon};

fn force(cell: u16, value: u16) -> Vec<Record> {
    (0..3)
        .map(|channel| Record::Event(Event { cell, modality: Modality::Force, channel, value, time_offset_us: 0 }))
        .collect()
}

/// A KEYFRAME snapshot of the first 20 cells at rest, `pressed` pushing `by` counts on each force
/// channel.
fn snapshot(config: &skind::config::Config, pressed: u16, by: u16) -> Vec<Record> {
    let cells = &config.skin().cells[..20];
    cells
        .iter()
        .map(|c| {
            let mut f: [u16; 3] = std::array::from_fn(|ch| (c.baseline[ch] * 1023.0).round() as u16);
            if c.id == pressed {
                f = f.map(|v| v + by);
            }
            Record::Keyframe(KeyframeEntry {
                snapshot: 1,
                cells_total: cells.len() as u16,
                mode: skin_protocol::Mode::Event,
                event_mask: EventMask::ALL,
                sample: CellSample { cell: c.id, force: f, ..Default::default() },
            })
        })
        .collect()
}

/// Heartbeats every 20 ms (and the commands served) until `done` holds; returns the status.
async fn until(
    daemon: &Daemon,
    b: &mut HandBox,
    what: &str,
    done: impl Fn(&StatusReport, &HandBox) -> bool,
) -> StatusReport {
    poll_until(what, Duration::from_millis(20), || {
        b.beat();
        let s = daemon.handler.status();
        if done(&s, b) { Ok(s) } else { Err(format!("{s:?}")) }
    })
    .await
}

#[test]
fn a_lost_release_is_recovered_by_a_keyframe() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (socket, ur, config) = arm_with_hand_driven_box().await;
        let daemon = start_daemon(&config, SkinMode::Event).await;
        let mut b = HandBox::new(socket, &daemon);
        until(&daemon, &mut b, "active", |s, _| s.state == "active").await;

        let cell = &config.skin().cells[0];
        let rest: [u16; 3] = std::array::from_fn(|ch| (cell.baseline[ch] * 1023.0).round() as u16);
        b.send(&force(cell.id, rest[0] + 150));
        let s = until(&daemon, &mut b, "touch seen", |s, _| s.cells_active == 1).await;
        assert_eq!(s.boxes[0].counters.sequence_gaps, 0);
        // Asked once at the start (the mode was taken), then only for the loss below.
        until(&daemon, &mut b, "the start's snapshot asked for", |_, b| b.keyframe_requests == 1).await;
        b.keyframe_requests = 0;

        // The release is lost on the way: its sequence number is skipped.
        b.sequence += 1;
        let s = until(&daemon, &mut b, "keyframe asked for", |_, b| b.keyframe_requests > 0).await;
        assert_eq!(s.cells_active, 1, "the daemon still sees the touch");
        assert_eq!(
            (s.boxes[0].counters.sequence_gaps, s.boxes[0].counters.keyframe_requests),
            (1, 1),
            "{:?}",
            s.boxes[0]
        );

        // The box answers with its snapshot: the cell at rest (and every other cell).
        let snapshot = snapshot(&config, cell.id, 0);
        b.send(&snapshot);
        let s = until(&daemon, &mut b, "touch ended", |s, _| s.cells_active == 0).await;
        assert_eq!(s.boxes[0].counters.keyframe_requests, 1, "one loss, one request");
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}

/// skind restarts while a hand rests on the skin: the box, already in event mode, sends nothing
/// for a cell held still. Once the box acknowledged the mode the daemon asks for a snapshot, and
/// the touch is felt from it (before, the cell stayed at zero until it moved).
#[test]
fn a_touch_held_across_a_restart_is_felt_from_the_starts_snapshot() {
    let _turn = crate::support::whole_machine();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
    rt.block_on(async {
        let (socket, ur, config) = arm_with_hand_driven_box().await;
        let daemon = start_daemon(&config, SkinMode::Event).await;
        let mut b = HandBox::new(socket, &daemon);
        let s = until(&daemon, &mut b, "snapshot asked for", |_, b| b.keyframe_requests == 1).await;
        assert_eq!(s.cells_active, 0);
        let cell = config.skin().cells[0].id;
        b.send(&snapshot(&config, cell, 150));
        let s = until(&daemon, &mut b, "the held touch felt", |s, _| s.cells_active == 1).await;
        assert_eq!(s.boxes[0].counters.sequence_gaps, 0, "no loss: the snapshot came on the start's request");
        let _ = daemon.stop(Duration::from_millis(500)).await;
        drop(ur);
    });
}
