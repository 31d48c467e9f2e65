//! Dashboard server commands (TCP 29999), with UR's answer formats.

use skind::rtde::state::{robot_mode, runtime_state, safety_mode};

use super::controller::{Controller, ProgramPhase};

fn robot_mode_name(m: i32) -> &'static str {
    match m {
        robot_mode::NO_CONTROLLER => "NO_CONTROLLER",
        robot_mode::DISCONNECTED => "DISCONNECTED",
        robot_mode::CONFIRM_SAFETY => "CONFIRM_SAFETY",
        robot_mode::BOOTING => "BOOTING",
        robot_mode::POWER_OFF => "POWER_OFF",
        robot_mode::POWER_ON => "POWER_ON",
        robot_mode::IDLE => "IDLE",
        robot_mode::BACKDRIVE => "BACKDRIVE",
        robot_mode::RUNNING => "RUNNING",
        _ => "UNKNOWN",
    }
}

fn safety_name(m: i32) -> &'static str {
    match m {
        safety_mode::NORMAL => "NORMAL",
        safety_mode::REDUCED => "REDUCED",
        safety_mode::PROTECTIVE_STOP => "PROTECTIVE_STOP",
        safety_mode::RECOVERY => "RECOVERY",
        safety_mode::SAFEGUARD_STOP => "SAFEGUARD_STOP",
        safety_mode::SYSTEM_EMERGENCY_STOP => "SYSTEM_EMERGENCY_STOP",
        safety_mode::ROBOT_EMERGENCY_STOP => "ROBOT_EMERGENCY_STOP",
        safety_mode::VIOLATION => "VIOLATION",
        safety_mode::FAULT => "FAULT",
        _ => "UNKNOWN",
    }
}

fn program_state(c: &Controller) -> &'static str {
    match c.runtime_state {
        runtime_state::PLAYING | runtime_state::RESUMING => "PLAYING",
        runtime_state::PAUSED | runtime_state::PAUSING => "PAUSED",
        _ => "STOPPED",
    }
}

/// The answer to one command line, and whether to close the connection.
pub fn answer(c: &mut Controller, line: &str) -> (String, bool) {
    let cmd = line.trim();
    let lower = cmd.to_ascii_lowercase();
    if let Some(file) = cmd.get(5..).filter(|_| lower.starts_with("load ")).map(str::trim) {
        // A pendant program: it plays (`play`) without reading or writing skind's registers.
        if c.runtime_state == runtime_state::PLAYING {
            return (format!("Error while loading program: {file}"), false);
        }
        c.loaded_urp = Some(file.to_string());
        return (format!("Loading program: {file}"), false);
    }
    let a = match lower.as_str() {
        "robotmode" => format!("Robotmode: {}", robot_mode_name(c.robot_mode)),
        "safetymode" => format!("Safetymode: {}", safety_name(c.safety_mode)),
        "safetystatus" => format!("Safetystatus: {}", safety_name(c.safety_mode)),
        "programstate" => format!("{} {}", program_state(c), c.program_name),
        "running" => format!("Program running: {}", c.runtime_state == runtime_state::PLAYING),
        "get loaded program" => format!("Loaded program: {}", c.program_name),
        "play" => {
            if c.play() {
                "Starting program".into()
            } else if let Some(file) = c.loaded_urp.clone().filter(|_| c.phase != ProgramPhase::Paused) {
                match c.play_pendant(&file) {
                    Ok(()) => "Starting program".into(),
                    Err(_) => "Failed to execute: play".into(),
                }
            } else {
                "Failed to execute: play".into()
            }
        }
        "pause" => {
            if c.pause() {
                "Pausing program".into()
            } else {
                "Failed to execute: pause".into()
            }
        }
        "stop" => {
            let a = c.stop_deceleration;
            c.stop_program(a);
            "Stopped".into()
        }
        "power on" => {
            if c.safety_mode == safety_mode::NORMAL && c.robot_mode == robot_mode::POWER_OFF {
                c.robot_mode = robot_mode::IDLE;
            }
            "Powering on".into()
        }
        "power off" => {
            c.robot_mode = robot_mode::POWER_OFF;
            c.arm.halt();
            "Powering off".into()
        }
        "brake release" => {
            if matches!(c.robot_mode, robot_mode::IDLE | robot_mode::POWER_ON) {
                c.robot_mode = robot_mode::RUNNING;
            }
            "Brake releasing".into()
        }
        "unlock protective stop" => {
            if c.safety_mode == safety_mode::PROTECTIVE_STOP {
                c.clear_safety();
                "Protective stop releasing".into()
            } else {
                "Cannot unlock protective stop: the robot is not protective stopped".into()
            }
        }
        "close safety popup" => "closing safety popup".into(),
        "close popup" => "closing popup".into(),
        "restart safety" => {
            c.clear_safety();
            c.robot_mode = robot_mode::POWER_OFF;
            "Restarting safety".into()
        }
        "is in remote control" => "true".into(),
        "polyscopeversion" => {
            let v = c.version;
            format!("URSoftware {}.{}.{}.{} (ur-sim)", v.major, v.minor, v.bugfix, v.build)
        }
        "version" => {
            let v = c.version;
            format!("{}.{}.{}.{}", v.major, v.minor, v.bugfix, v.build)
        }
        "get serial number" => "20255500001".into(),
        "get robot model" => match c.flavour {
            super::controller::Flavour::Cb3 => "UR5".into(),
            super::controller::Flavour::ESeries => "UR5e".into(),
        },
        "get operational mode" => "NONE".into(),
        "quit" => return ("Disconnected".into(), true),
        "shutdown" => return ("Shutting down".into(), true),
        _ => format!("could not understand: '{cmd}'"),
    };
    (a, false)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::ursim::controller::Flavour;

    #[test]
    fn answers_in_ur_format() {
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
        assert_eq!(answer(&mut c, "robotmode").0, "Robotmode: RUNNING");
        assert_eq!(answer(&mut c, "safetystatus\r").0, "Safetystatus: NORMAL");
        assert_eq!(answer(&mut c, "programState").0, "STOPPED <unnamed>");
        assert_eq!(answer(&mut c, "is in remote control").0, "true");
        c.protective_stop("test");
        assert_eq!(answer(&mut c, "safetymode").0, "Safetymode: PROTECTIVE_STOP");
        assert_eq!(answer(&mut c, "unlock protective stop").0, "Protective stop releasing");
        assert_eq!(answer(&mut c, "safetymode").0, "Safetymode: NORMAL");
        assert_eq!(answer(&mut c, "bogus").0, "could not understand: 'bogus'");
        assert!(answer(&mut c, "quit").1);
    }

    #[test]
    fn a_loaded_urp_plays_as_a_program_that_is_not_skinds_until_stopped() {
        let mut c = Controller::new(Flavour::ESeries, Flavour::ESeries.default_version(), [0.0; 6]);
        assert_eq!(answer(&mut c, "play").0, "Failed to execute: play");
        assert_eq!(answer(&mut c, "load /programs/pick.urp").0, "Loading program: /programs/pick.urp");
        assert_eq!(answer(&mut c, "play").0, "Starting program");
        assert_eq!(answer(&mut c, "programState").0, "PLAYING /programs/pick.urp");
        assert_eq!(c.phase, ProgramPhase::Pendant);
        assert_eq!(answer(&mut c, "load other.urp").0, "Error while loading program: other.urp");
        assert_eq!(answer(&mut c, "play").0, "Failed to execute: play");
        // It writes nothing: the echo register keeps what was there.
        c.outputs.int[24] = 57;
        for _ in 0..10 {
            c.tick();
        }
        assert_eq!(c.outputs.int[24], 57);
        assert_eq!(answer(&mut c, "stop").0, "Stopped");
        assert_eq!(answer(&mut c, "programState").0, "STOPPED /programs/pick.urp");
    }
}
