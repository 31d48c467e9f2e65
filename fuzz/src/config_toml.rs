//! `config_toml`: arbitrary text into the config loader and validator (`skind::config::parse_with`,
//! no file IO: a cells file the text names comes from the input too), then the write-back that
//! `skinctl thresholds set`, `skinctl tune --apply` and `set_event_deltas` do (`writeback`, with
//! toml_edit) of values the daemon would accept into the same text.
//!
//! Input: 1 option byte, 7 + 2 + 2 little-endian u16 (thresholds and gains, event deltas, two
//! baselines), then the config text; a NUL byte in it starts the cells file's text (otherwise a
//! built-in four-cell table).
//!
//! Invariants: a refused text gets at least one error, each with a message and a place inside the
//! text; an accepted one starts (the cell index, the RTDE session and robot program, every UDP
//! box's socket settings, the pipeline and one tick); writing accepted values back into an
//! accepted text gives a text that is accepted again, with exactly those values and nothing else
//! changed.

use std::path::{Path, PathBuf};

use skind::config::{Config, ConfigErrors, FusionReach};
use skind::control_socket::writeback;
use skind::control_socket::{CellBaseline, PARAM_KEYS, Params};
use skind::daemon::BoxSetup;
use skind::pipeline::{Pipeline, RobotInput, TickInput};
use skind::rtde::{ProgramParams, SessionConfig, render_program};
use skind::runtime::net::SocketConfig;
use skind::skin::CellIndex;
use skind::skin::{Gains, SkinMode, SkinParams, Thresholds};

use crate::input::Input;

/// A cells file of four cells on box 1 (config/minimal.toml's).
const CELLS: &str = "[[cell]]\nid = 1\nlink = 3\ntranslation = [-0.2, 0.0, 0.06]\nrotation = [1.0, 0.0, 0.0, 0.0]\n\n\
[[cell]]\nid = 2\nlink = 3\ntranslation = [-0.2, 0.06, 0.0]\nrotation = [0.7071067811865476, -0.7071067811865476, 0.0, 0.0]\n\n\
[[cell]]\nid = 3\nlink = 2\ntranslation = [-0.25, 0.0, 0.19]\nrotation = [1.0, 0.0, 0.0, 0.0]\nbaseline = [0.004, 0.004, 0.004, 0.01] # tuned\n\n\
[[cell]]\nid = 4\nlink = 5\ntranslation = [0.0, 0.0, 0.05]\nrotation = [1.0, 0.0, 0.0, 0.0]\n";

const PATH: &str = "/fuzz/arm.toml";

fn parse(text: &str, cells: &str) -> Result<Config, ConfigErrors> {
    skind::config::parse_with(text, PATH, &mut |_p: &Path| Ok(cells.to_string()))
}

/// A parameter value from two bytes: small fractions, whole numbers, edge values, or unchanged.
fn value(v: u16, old: f64) -> f64 {
    match v >> 14 {
        0 => f64::from(v & 0x3FFF) / 1e4,
        1 => f64::from(v & 0x3FFF),
        2 => [0.0, -0.0, f64::MIN_POSITIVE, 1e-300, 1e300, f64::MAX, 0.1, 1.0 / 3.0][usize::from(v & 7)],
        _ => old,
    }
}

pub fn config_toml(data: &[u8]) {
    let mut input = Input::new(data);
    let Some(_opts) = input.u8() else { return };
    let Some(numbers) = input.take(22) else { return };
    let words: Vec<u16> = numbers.chunks(2).map(|c| u16::from_le_bytes([c[0], c[1]])).collect();
    let rest = input.rest();
    let (text, cells) = match rest.iter().position(|&b| b == 0) {
        Some(i) => {
            (String::from_utf8_lossy(&rest[..i]).into_owned(), String::from_utf8_lossy(&rest[i + 1..]).into_owned())
        }
        None => (String::from_utf8_lossy(rest).into_owned(), CELLS.to_string()),
    };
    let cfg = match parse(&text, &cells) {
        Ok(c) => c,
        Err(errors) => {
            refused(&errors, &text, &cells);
            return;
        }
    };
    starts(&cfg);

    // Thresholds and gains, as `set_params` takes them: each key checked, the set against what
    // the cells can report.
    let mut p = Params { thresholds: cfg.thresholds(), gains: cfg.gains() };
    for (k, key) in PARAM_KEYS.iter().enumerate() {
        let old = p.get(key).unwrap_or_default();
        let _ = p.set(key, value(words[k], old));
    }
    let reach = FusionReach::of_scales(cfg.skin().cells.iter().map(|c| c.scale));
    if p.validate_within(reach.as_ref()).is_ok() {
        let written = writeback::params_into(&text, &p).expect("an accepted config takes its parameters back");
        let back = parse(&written, &cells).unwrap_or_else(|e| panic!("written parameters refused: {e}\n{written}"));
        assert_eq!((back.thresholds(), back.gains()), (p.thresholds, p.gains), "the values written");
        same(&back, &cfg, (p.thresholds, p.gains), cfg.skin(), "parameters");
    }

    // The boxes' send-on-delta thresholds, as `set_event_deltas` takes them.
    let (force, proximity) = (words[7], words[8]);
    if skind::config::check_event_delta_force(force).is_ok()
        && skind::config::check_event_delta_proximity(proximity).is_ok()
    {
        let written = writeback::event_deltas_into(&text, force, proximity).expect("an accepted config has [skin]");
        let back = parse(&written, &cells).unwrap_or_else(|e| panic!("written event deltas refused: {e}\n{written}"));
        assert_eq!((back.skin().event_delta_force, back.skin().event_delta_proximity), (force, proximity));
        let mut want = cfg.skin().clone();
        want.event_delta_force = force;
        want.event_delta_proximity = proximity;
        same(&back, &cfg, (cfg.thresholds(), cfg.gains()), &want, "event deltas");
    }

    // Baselines of the first cell and an unknown one, as `skinctl tune --apply` writes them.
    let Some(first) = cfg.skin().cells.first() else { return };
    let b = |w: u16| f64::from(w) / f64::from(u16::MAX);
    let baseline = [b(words[9]), b(words[10]), b(words[9] ^ words[10]), 0.5];
    let unknown = (1..=u16::MAX).find(|id| cfg.skin().cells.iter().all(|c| c.id != *id)).unwrap_or(0);
    let rows = [CellBaseline { id: first.id, baseline }, CellBaseline { id: unknown, baseline }];
    let inline = writeback::cells_file_in(&text).expect("an accepted config is TOML").is_none();
    let target = if inline { &text } else { &cells };
    let (written, missing) = writeback::baselines_into(target, inline, &rows).expect("an accepted table has cell rows");
    assert_eq!(missing, [unknown], "the unknown cell is reported");
    let back = if inline { parse(&written, &cells) } else { parse(&text, &written) };
    let back = back.unwrap_or_else(|e| panic!("written baselines refused: {e}\n{written}"));
    let mut want = cfg.skin().clone();
    // Every row of the id gets the baseline (ids are unique in an accepted table).
    for c in want.cells.iter_mut().filter(|c| c.id == first.id) {
        c.baseline = baseline.map(writeback::round);
    }
    assert_eq!(back.skin().cells, want.cells, "the baselines written");
    same(&back, &cfg, (cfg.thresholds(), cfg.gains()), &want, "baselines");
}

/// Everything the daemon takes from the config the same as `cfg`'s, but the thresholds and gains
/// `(thresholds, gains)` and the skin `skin` that were written.
fn same(back: &Config, cfg: &Config, parameters: (Thresholds, Gains), skin: &SkinParams, what: &str) {
    assert_eq!(back.robot(), cfg.robot(), "{what}: robot");
    assert_eq!(back.skin(), skin, "{what}: skin");
    assert_eq!((back.thresholds(), back.gains()), parameters, "{what}: parameters");
    assert_eq!(back.rtde(), cfg.rtde(), "{what}: rtde");
    assert_eq!(back.runtime(), cfg.runtime(), "{what}: runtime");
    assert_eq!(back.file().control, cfg.file().control, "{what}: control");
}

/// A refused text: errors, each saying what, inside the file it names.
fn refused(errors: &ConfigErrors, text: &str, cells: &str) {
    assert!(!errors.0.is_empty(), "refused without an error");
    for e in &errors.0 {
        assert!(!e.message.is_empty(), "an error without a message: {e:?}");
        assert!(e.file == Path::new(PATH) || e.file == PathBuf::from("/fuzz").join(cells_name(text)), "{e:?}");
        let lines = text.split('\n').count().max(cells.split('\n').count());
        assert!(e.line <= lines, "{e}: past the last line");
        assert!(!e.to_string().is_empty());
    }
}

/// The cells file a text names (as the loader joins it), or an empty name.
fn cells_name(text: &str) -> PathBuf {
    writeback::cells_file_in(text).ok().flatten().unwrap_or_default()
}

/// What the daemon derives from a config when it starts, short of sockets and threads.
fn starts(cfg: &Config) {
    CellIndex::new(&cfg.skin().cells).expect("an accepted cell table indexes");
    SessionConfig::from_section(cfg.rtde()).expect("an accepted [rtde] sets up a session");
    ProgramParams::from_section(cfg.rtde())
        .and_then(|p| render_program(&p))
        .expect("an accepted [rtde] renders the robot program");
    for b in &cfg.skin().boxes {
        if b.transport == skind::skin::Transport::Udp {
            SocketConfig::from_box(b).expect("an accepted UDP box has its socket settings");
        }
    }
    let _ = BoxSetup::from_config(cfg.skin());
    // Large tables are the benchmarks' business: a pipeline for at most 64 cells here.
    if cfg.skin().cells.len() <= 64 {
        for mode in [SkinMode::Data, SkinMode::Event] {
            let mut p = Pipeline::new(&cfg.pipeline(), mode, false);
            let q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0];
            let robot = RobotInput { stamp_ns: 1_000_000, q, qd: [0.0; 6], safety_normal: true, program_playing: true };
            let out = p.tick(&TickInput { now_ns: 1_000_000, robot: Some(robot), rtde_connected: true, overruns: 0 });
            assert!(out.qd_cmd.iter().all(|v| v.is_finite()));
        }
    }
}
