//! The control socket's messages: one JSON object per line each way (docs/control-socket.md).
//! Shared by the daemon (server side) and skinctl (client side).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::params::Params;
use crate::calibration::NoiseReport;
use crate::config::schema::SkinModeDef;
use crate::control::behaviour::Preset;
use crate::skin::SkinMode;

/// An optional [`SkinMode`], spelt as the config spells a mode.
mod optional_mode {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use crate::config::schema::SkinModeDef;
    use crate::skin::SkinMode;

    #[derive(Serialize, Deserialize)]
    struct Mode(#[serde(with = "SkinModeDef")] SkinMode);

    pub fn serialize<S: Serializer>(mode: &Option<SkinMode>, s: S) -> Result<S::Ok, S::Error> {
        mode.map(Mode).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<SkinMode>, D::Error> {
        Ok(Option::<Mode>::deserialize(d)?.map(|Mode(m)| m))
    }
}
use crate::pipeline::accept::counters::BoxCountersSnapshot;

/// Longest request line accepted [bytes, without the newline].
pub const MAX_REQUEST_BYTES: usize = 64 * 1024;

/// [`Preset`] on the wire, spelt as the config spells it (`control.behaviour`, [`Preset::name`]).
#[derive(Serialize, Deserialize)]
#[serde(remote = "Preset", rename_all = "kebab-case")]
enum PresetDef {
    Reactive,
    JointCompliant,
    JointSpline,
    Kinesthetic,
}

/// An optional [`Preset`], spelt as [`PresetDef`].
mod optional_preset {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    use crate::control::behaviour::Preset;

    #[derive(Serialize, Deserialize)]
    struct Named(#[serde(with = "super::PresetDef")] Preset);

    pub fn serialize<S: Serializer>(preset: &Option<Preset>, s: S) -> Result<S::Ok, S::Error> {
        preset.map(Named).serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Option<Preset>, D::Error> {
        Ok(Option::<Named>::deserialize(d)?.map(|Named(p)| p))
    }
}

/// A new per-cell baseline [force1, force2, force3, proximity] (normalised, as in the cell table).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellBaseline {
    pub id: u16,
    pub baseline: [f64; 4],
}

/// Largest number of baselines in one `set_baselines` request (keeps the line under the limit).
pub const MAX_BASELINES_PER_REQUEST: usize = 256;

/// A request: `{"cmd": "...", ...}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case", deny_unknown_fields)]
pub enum Request {
    /// The daemon's state: [`StatusReport`].
    Status,
    /// The current thresholds and gains.
    GetParams,
    /// Changes some of them: `{"cmd":"set_params","values":{"f_c_th":0.02,"alpha_c":35}}`. The
    /// merged set is validated as a whole and applied at one tick boundary, or refused whole.
    /// `null` for a value (what JSON writers make of NaN) is a bad request naming the key.
    SetParams {
        #[serde(deserialize_with = "super::finite::finite_values")]
        values: BTreeMap<String, f64>,
    },
    /// Switches the transport mode of all boxes (COMMAND frames) and of the controller.
    SetMode {
        #[serde(with = "SkinModeDef")]
        mode: SkinMode,
    },
    SetBehaviour {
        #[serde(with = "PresetDef")]
        behaviour: Preset,
    },
    /// Leaves Faulted once the cause has cleared (manual recovery).
    Recover,
    /// Starts (or restarts, forgetting what was collected) the per-cell noise collection.
    NoiseStart,
    /// Stops collecting; the statistics stay fetchable.
    NoiseStop,
    /// The statistics so far; histograms only when asked (large).
    NoiseFetch {
        #[serde(default)]
        histograms: bool,
    },
    /// New per-cell baselines (e.g. from `skinctl tune --apply`), applied at a tick boundary.
    SetBaselines { cells: Vec<CellBaseline> },
    /// New send-on-delta thresholds of every box (`[skin] event_delta_force`,
    /// `event_delta_proximity`, raw counts): SET_THRESHOLD to every box now, and with every
    /// set-up from then on. `{"cmd":"set_event_deltas","force":6,"proximity":150}`
    SetEventDeltas { force: u16, proximity: u16 },
}

impl Request {
    /// Whether the request changes the daemon's state (a refusal then says that nothing
    /// changed), rather than only reading it.
    pub fn changes_state(&self) -> bool {
        !matches!(self, Request::Status | Request::GetParams | Request::NoiseFetch { .. })
    }

    /// The request's `cmd`.
    pub fn cmd(&self) -> &'static str {
        match self {
            Request::Status => "status",
            Request::GetParams => "get_params",
            Request::SetParams { .. } => "set_params",
            Request::SetMode { .. } => "set_mode",
            Request::SetBehaviour { .. } => "set_behaviour",
            Request::Recover => "recover",
            Request::NoiseStart => "noise_start",
            Request::NoiseStop => "noise_stop",
            Request::NoiseFetch { .. } => "noise_fetch",
            Request::SetBaselines { .. } => "set_baselines",
            Request::SetEventDeltas { .. } => "set_event_deltas",
        }
    }

    /// The requests a reserved connection answers (docs/control-socket.md, "Connections"): what
    /// an operator needs to see the daemon and take the arm back, each answered at once with a
    /// small reply. Tuning (`set_params`, the noise collection, baselines, event thresholds) waits
    /// for an ordinary connection.
    pub const RESERVED: [&'static str; 5] = ["status", "get_params", "recover", "set_mode", "set_behaviour"];

    /// Whether a reserved connection answers this request ([`Request::RESERVED`]).
    pub fn is_reserved(&self) -> bool {
        Request::RESERVED.contains(&self.cmd())
    }
}

/// A reply: `{"ok":true, ...}` or `{"ok":false,"error":"..."}`. Which fields are present depends on
/// the request.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Reply {
    pub ok: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub status: Option<StatusReport>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub params: Option<Params>,
    /// Version of the published parameter set (`get_params`, `set_params`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub version: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none", with = "optional_mode")]
    pub mode: Option<SkinMode>,
    #[serde(default, skip_serializing_if = "Option::is_none", with = "optional_preset")]
    pub behaviour: Option<Preset>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub message: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseReport>,
}

impl Reply {
    pub fn ok() -> Self {
        Self { ok: true, ..Self::default() }
    }

    pub fn error(msg: impl Into<String>) -> Self {
        Self { ok: false, error: Some(msg.into()), ..Self::default() }
    }
}

/// Tick-lateness or compute-time percentiles [us].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
}

/// One interface box in the status: its ingress counters (the daemon's own
/// [`BoxCountersSnapshot`], flattened into this object), how long ago it was heard and what it
/// is commanded.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct BoxStatus {
    #[serde(flatten)]
    pub counters: BoxCountersSnapshot,
    /// How long ago the box's newest frame arrived [ms]; absent: not heard yet.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_heard_ms: Option<f64>,
    /// What the daemon commands the box into with every SET_MODE (docs/runtime.md, "Box set-up").
    #[serde(default)]
    pub setup: BoxSetupStatus,
}

/// The rate and send-on-delta thresholds a box is commanded (`[skin]`, or `set_event_deltas`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct BoxSetupStatus {
    pub rate_hz: u16,
    pub event_delta_force: u16,
    pub event_delta_proximity: u16,
}

/// CPU use of one thread (user + sys per second of wall time, percent of one core).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ThreadCpu {
    pub name: String,
    pub cpu_percent: f64,
    /// SCHED_FIFO priority as the kernel reports it (`None`: normal scheduling).
    #[serde(default)]
    pub fifo_priority: Option<i32>,
    /// The core the thread is pinned to (`None`: it may run on several).
    #[serde(default)]
    pub core: Option<usize>,
}

/// Event-mode rest: the control loop and the RTDE link slow down while nothing touches the skin
/// and the arm is at rest.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RestStatus {
    /// Resting now.
    pub resting: bool,
    /// Rests entered since start.
    pub rests: u64,
    /// Rests cut short by skin records or a request.
    pub woken: u64,
    /// RTDE exchanges made while resting.
    pub link_exchanges: u64,
    /// Rest period [ms] (0: never rests).
    pub period_ms: u64,
}

/// The RTDE link.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RtdeStatus {
    pub connected: bool,
    /// skind's program plays (confirmed by its echo of skind's command counter).
    pub program_running: bool,
    /// A program that is not skind's plays (it echoes none of skind's counters): skind leaves it
    /// alone until `skinctl recover`.
    #[serde(default)]
    pub foreign_program: bool,
    /// The controller's safety mode as reported (`"normal"`, `"protective_stop"`, ...).
    pub safety_mode: String,
    /// Age of the newest robot state [ms]; absent (or `null`): no robot state yet (robot off,
    /// not yet connected). Never infinite: JSON has no infinity, and a status reply must read
    /// back exactly when the operator needs it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_age_ms: Option<f64>,
    pub frequency_hz: f64,
    /// Commands sent at once on the control loop's ring (phase slip, end of a rest).
    #[serde(default)]
    pub prompt_sends: u64,
    /// Nonzero commands sent as zero because the control loop had not refreshed them within
    /// `stale_after_ms`.
    #[serde(default)]
    pub stale_commands: u64,
    /// Robot programs uploaded again after their run watchdog ended them (skind had stalled).
    #[serde(default)]
    pub program_restarts: u64,
    /// Program uploads that failed (refused, timed out, broke off); each is tried again 2 s later.
    #[serde(default)]
    pub upload_failures: u64,
    /// Robot-state reads of the control loop that overlapped the link's write on every attempt
    /// (it kept the previous state, whose age is still checked).
    #[serde(default)]
    pub contended_reads: u64,
    /// Command reads of the link that overlapped the control loop's write on every attempt (it
    /// sent the command it had read before, whose age is still checked).
    #[serde(default)]
    pub contended_command_reads: u64,
    /// RTDE streams lost after they were set up (closed, stalled, undecodable bytes).
    #[serde(default)]
    pub stream_losses: u64,
    /// Connection attempts that failed.
    #[serde(default)]
    pub connect_failures: u64,
    /// The newest RTDE error, if any since the start (absent while there has been none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_error: Option<LastRtdeError>,
}

/// The newest RTDE error.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LastRtdeError {
    pub message: String,
    /// How long ago it came [s].
    pub age_s: f64,
}

/// What `status` returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatusReport {
    /// Supervisor state: `starting`, `connecting`, `ready`, `active`, `faulted`, `recovering`.
    pub state: String,
    /// Why it is in that state (the fault reason when faulted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(with = "SkinModeDef")]
    pub mode: SkinMode,
    #[serde(with = "PresetDef")]
    pub behaviour: Preset,
    pub uptime_s: f64,
    pub cells_total: u32,
    pub cells_active: u32,
    /// Cells taken for silent: data mode, not heard for `skin_silence_ms` while their box
    /// sends; event mode, left out of a complete snapshot. Their force is zeroed until they send
    /// again.
    #[serde(default)]
    pub cells_silent: u32,
    /// Records of late frames that set nothing: a newer frame had set every channel they carry
    /// (SPEC.md 3.3, freshness).
    #[serde(default)]
    pub stale_records: u64,
    pub ticks: u64,
    pub overruns: u64,
    pub lateness_us: Percentiles,
    pub compute_us: Percentiles,
    /// Sum of every tick's compute time since start [us] (the controller's own work, without
    /// waking up).
    #[serde(default)]
    pub compute_total_us: f64,
    pub boxes: Vec<BoxStatus>,
    pub threads: Vec<ThreadCpu>,
    pub rtde: RtdeStatus,
    #[serde(default)]
    pub rest: RestStatus,
    /// Version of the parameter set the control thread runs with.
    pub params_version: u64,
    /// Faults since the daemon started, per reason (only reasons that faulted), in the
    /// supervisor's order.
    #[serde(default)]
    pub faults: Vec<FaultCount>,
    /// The newest fault, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_fault: Option<LastFault>,
    /// Request lines this control socket has answered since the start.
    #[serde(default)]
    pub control_socket: RequestCounters,
    /// The recording (`skind --record`), when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recording: Option<RecordingStatus>,
}

/// The recording of the per-tick trace.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct RecordingStatus {
    pub path: String,
    /// Rows written to the file.
    pub rows: u64,
    /// Ticks the control thread could not queue for the recorder (it fell behind).
    pub dropped: u64,
    /// Rows not written because writing had failed.
    pub unwritten: u64,
    /// The write error that stopped the recording.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// What the control socket has done since the start: request lines answered, by outcome, and
/// connections, by how they were served and how the server ended them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RequestCounters {
    /// Every line answered (blank lines are skipped, not answered).
    pub requests: u64,
    /// Lines that were not a request: not JSON, an unknown `cmd`, a wrong or unknown field, too
    /// long.
    pub malformed: u64,
    /// Requests answered with an error (a value out of range, a mode that cannot be switched to
    /// now, ...): nothing changed.
    pub refused: u64,
    /// Connections served, ordinary and reserved.
    #[serde(default)]
    pub connections: u64,
    /// Of those, served on a reserved connection (every ordinary one was busy).
    #[serde(default)]
    pub reserved_connections: u64,
    /// Connections turned away with `control socket full`: every connection, the reserved ones
    /// too, was busy.
    #[serde(default)]
    pub turned_away: u64,
    /// Connections closed because no request began within the idle timeout.
    #[serde(default)]
    pub idle_timeouts: u64,
    /// Connections closed because a request line did not arrive whole in time (half a line, a
    /// byte now and then) or a reply was not read in time.
    #[serde(default)]
    pub stall_timeouts: u64,
}

/// How often one reason has faulted the daemon.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct FaultCount {
    /// The reason as the supervisor names it (`skin silence`, `stale robot state`, ...).
    pub reason: String,
    pub count: u64,
}

/// The newest fault.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LastFault {
    pub reason: String,
    /// How long ago it was entered [s].
    pub ago_s: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Before the first robot state (robot off, not yet connected) the status has no state age:
    /// the reply reads back whole, and a `null` age (what an infinite one became) reads as none.
    #[test]
    fn a_status_reply_without_robot_state_can_be_read_back() {
        use crate::control_socket::ControlHandler;
        use crate::control_socket::mock::MockHandler;
        let params = super::super::Params {
            thresholds: crate::skin::Thresholds {
                f_c_th: 0.015,
                f_p_th: 0.05,
                f_z_th: 0.2,
                f_z_e_th: 0.05,
                q_e_th: 0.0005,
            },
            gains: crate::skin::Gains { alpha_c: 40.0, alpha_p: 5.0 },
        };
        let mut status = MockHandler::new(params, &[1, 2], None).status();
        status.rtde.state_age_ms = None;
        let reply = Reply { status: Some(status.clone()), ..Reply::ok() };
        let line = serde_json::to_string(&reply).unwrap();
        assert!(!line.contains("state_age_ms"), "absent without a state: {line}");
        let back: Reply = serde_json::from_str(&line).expect("the daemon's own reply reads back");
        assert_eq!(back.status.as_ref(), Some(&status));
        let with_null = line.replace(r#""safety_mode":"normal""#, r#""safety_mode":"normal","state_age_ms":null"#);
        assert_ne!(with_null, line);
        let back: Reply = serde_json::from_str(&with_null).unwrap();
        assert_eq!(back.status.unwrap().rtde.state_age_ms, None);
        status.rtde.state_age_ms = Some(2.5);
        let line = serde_json::to_string(&status).unwrap();
        assert!(line.contains(r#""state_age_ms":2.5"#), "{line}");
    }

    #[test]
    fn requests_have_the_documented_shape() {
        let r: Request = serde_json::from_str(r#"{"cmd":"set_params","values":{"f_c_th":0.02}}"#).unwrap();
        assert_eq!(r, Request::SetParams { values: [("f_c_th".to_string(), 0.02)].into() });
        let r: Request = serde_json::from_str(r#"{"cmd":"set_behaviour","behaviour":"joint-compliant"}"#).unwrap();
        assert_eq!(r, Request::SetBehaviour { behaviour: Preset::JointCompliant });
        let r: Request = serde_json::from_str(r#"{"cmd":"set_mode","mode":"event"}"#).unwrap();
        assert_eq!(r, Request::SetMode { mode: SkinMode::Event });
        let r: Request = serde_json::from_str(r#"{"cmd":"noise_fetch"}"#).unwrap();
        assert_eq!(r, Request::NoiseFetch { histograms: false });
        assert_eq!(serde_json::to_string(&Request::Status).unwrap(), r#"{"cmd":"status"}"#);
        // Requests with arguments refuse unknown fields (a typo must not pass silently).
        assert!(serde_json::from_str::<Request>(r#"{"cmd":"set_mode","mode":"data","x":1}"#).is_err());
        assert!(serde_json::from_str::<Request>(r#"{"cmd":"noise_fetch","histogram":true}"#).is_err());
        assert!(serde_json::from_str::<Request>(r#"{"cmd":"set_behaviour","behaviour":"dance"}"#).is_err());
        assert!(serde_json::from_str::<Request>(r#"{"cmd":"reboot"}"#).is_err());
    }

    /// `cmd()` is the tag the request travels with, for every request.
    #[test]
    fn cmd_is_the_serialised_tag() {
        let all = [
            Request::Status,
            Request::GetParams,
            Request::SetParams { values: BTreeMap::new() },
            Request::SetMode { mode: SkinMode::Data },
            Request::SetBehaviour { behaviour: Preset::Reactive },
            Request::Recover,
            Request::NoiseStart,
            Request::NoiseStop,
            Request::NoiseFetch { histograms: false },
            Request::SetBaselines { cells: Vec::new() },
            Request::SetEventDeltas { force: 1, proximity: 1 },
        ];
        for r in &all {
            let v: serde_json::Value = serde_json::to_value(r).unwrap();
            assert_eq!(v["cmd"], r.cmd());
        }
        let mut reserved: Vec<&str> = all.iter().filter(|r| r.is_reserved()).map(Request::cmd).collect();
        let mut listed = Request::RESERVED.to_vec();
        reserved.sort_unstable();
        listed.sort_unstable();
        assert_eq!(reserved, listed, "every name in RESERVED is a request's");
    }

    #[test]
    fn replies_carry_only_what_they_have() {
        assert_eq!(serde_json::to_string(&Reply::ok()).unwrap(), r#"{"ok":true}"#);
        assert_eq!(serde_json::to_string(&Reply::error("no")).unwrap(), r#"{"ok":false,"error":"no"}"#);
        assert_eq!("kinesthetic".parse::<Preset>(), Ok(Preset::Kinesthetic));
        assert!("x".parse::<Preset>().unwrap_err().contains("reactive, joint-compliant"));
    }
}
