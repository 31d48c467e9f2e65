//! Physics of the sensor model: force under a pressing sphere, proximity as it approaches,
//! gravity in the accelerometer.

use crate::skinsim_common;

use core::f64::consts::FRAC_PI_2;

use skind::skin::SkinMode;
use skind_tools::skinsim::{Outbox, Scenario};
use skinsim_common::*;

/// A sphere of 3 cm radius coming down the normal of cell 1 of config/minimal.toml (link 3, at
/// [-0.20, 0, 0.06] in frame 3, normal +z3) from a 10 cm gap to 6 mm penetration, 0.5 s - 2.5 s.
fn press_cell_1() -> Scenario {
    Scenario::parse(
        r#"
        name = "press"
        duration_s = 3.0
        [robot]
        q = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
        [[object]]
        radius = 0.03
        anchor_link = 3
        [[object.waypoint]]
        t = 0.5
        p = [-0.20, 0.0, 0.19]
        [[object.waypoint]]
        t = 2.5
        p = [-0.20, 0.0, 0.084]
        "#,
    )
    .unwrap()
}

#[test]
fn a_pressed_cell_reports_force_and_a_far_cell_does_not() {
    let config = minimal();
    let mut sim = sim(&config, press_cell_1(), SkinMode::Data, 11);
    let mut out = Outbox::new();
    let mut last = Vec::new();
    for k in 0..=750u64 {
        out.clear();
        sim.step_scripted(k * 4_000_000, &mut out);
        last = out.to_vecs();
    }
    let samples: Vec<_> = last
        .iter()
        .flat_map(|(_, f)| skin_protocol::decode(f).unwrap().1.collect::<Vec<_>>())
        .filter_map(|r| if let skin_protocol::Record::Data(s) = r { Some(s) } else { None })
        .collect();
    assert_eq!(samples.len(), 4, "one DATA record per cell at t = 3 s");
    let pressed = samples.iter().find(|s| s.cell == 1).unwrap();
    let far = samples.iter().find(|s| s.cell == 3).unwrap();
    let truth = sim.truth(1).unwrap();
    // 6 mm into a 2000 N/m object: 12 N, straight down the normal.
    assert!((truth.force_n - 12.0).abs() < 1e-6, "force {}", truth.force_n);
    // The three channels sum to F / 40 N of full scale above the baseline (noise <= 1.5 counts,
    // drift <= 0.5 counts, per-cell baseline offset <= 1 count, rounding 0.5 per channel).
    let base: f64 = config.skin().cells[0].baseline[..3].iter().sum::<f64>() * 1024.0;
    let sum: f64 = pressed.force.iter().map(|&f| f64::from(f)).sum();
    let expected = 12.0 / 40.0 * 1024.0 + base;
    assert!((sum - expected).abs() <= 3.0 * (1.5 + 0.5 + 1.05 + 0.5), "force sum {sum} vs {expected}");
    // Centred contact: the taxels share it equally.
    for f in pressed.force {
        assert!((f64::from(f) - expected / 3.0).abs() <= 1.5 + 0.5 + 1.05 + 0.5, "{:?}", pressed.force);
    }
    assert!(pressed.proximity >= 65535 - 24 - 16, "proximity saturates at contact (less noise): {}", pressed.proximity);
    assert!(far.force.iter().all(|&f| f <= 8), "far cell reads its baseline only: {:?}", far.force);
    assert!(far.proximity < 1000, "far cell sees nothing: {}", far.proximity);
    assert_eq!(sim.truth(3).unwrap().force_n, 0.0);
}

#[test]
fn proximity_rises_monotonically_as_the_sphere_approaches() {
    let config = minimal();
    let mut sim = sim(&config, press_cell_1(), SkinMode::Data, 5);
    let mut out = Outbox::new();
    let (mut prev_truth, mut prev_raw) = (0.0, 0u16);
    let mut first_raw = None;
    let quiet = sim.sensor_model().quiet_delta()[1];
    for k in 125..=625u64 {
        out.clear();
        sim.step_scripted(k * 4_000_000, &mut out);
        let truth = sim.truth(1).unwrap();
        let raw = sim.last_sample(1).unwrap().proximity;
        assert!(truth.proximity >= prev_truth, "noise-free proximity never falls while approaching");
        assert!(
            u32::from(raw) + u32::from(quiet) >= u32::from(prev_raw),
            "raw proximity falls by no more than noise: {prev_raw} -> {raw}"
        );
        first_raw.get_or_insert(raw);
        prev_truth = truth.proximity;
        prev_raw = raw;
    }
    assert!(prev_truth > 0.99 && first_raw.unwrap() < 2000, "from nothing to saturation");
}

#[test]
fn accelerometer_reads_gravity_in_the_cell_frame() {
    let config = minimal();
    let mut sim = sim(&config, Scenario::idle(), SkinMode::Data, 5);
    let mut out = Outbox::new();
    sim.step(0, &[0.0; 6], &mut out);
    for id in 1..=4u16 {
        let s = sim.last_sample(id).unwrap();
        let t = sim.truth(id).unwrap();
        let cell = config.skin().cells.iter().find(|c| c.id == id).unwrap();
        let frames = skind::model::forward_kinematics(config.robot(), &[0.0; 6]);
        let r = frames.t[cell.link] * cell.pose;
        let up_in_cell = r.fixed_view::<3, 3>(0, 0).transpose() * nalgebra::Vector3::z() * 256.0;
        for j in 0..3 {
            assert!((f64::from(s.accel[j]) - up_in_cell[j]).abs() <= 2.0, "cell {id}: {:?} vs {up_in_cell:?}", s.accel);
        }
        assert!((t.normal.norm() - 1.0).abs() < 1e-9);
        // Temperature near the 28 degC ambient, in 0.5 degC steps.
        assert!((f64::from(s.temperature[0]) * 0.5 - 28.0).abs() <= 1.5);
    }
}

#[test]
fn a_moving_link_adds_its_acceleration() {
    let config = minimal();
    let mut sim = sim(&config, Scenario::idle(), SkinMode::Data, 5);
    let mut out = Outbox::new();
    // Joint 1 accelerates at 20 rad/s^2: q1 = 10 t^2.
    let mut accel = Vec::new();
    for k in 0..50u64 {
        let t = k as f64 * 0.004;
        sim.step(k * 4_000_000, &[10.0 * t * t, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0], &mut out);
        accel.push(sim.last_sample(4).unwrap().accel);
    }
    let static_g = accel[0];
    let moving = accel[40];
    let change: i32 = (0..3).map(|j| (i32::from(moving[j]) - i32::from(static_g[j])).abs()).sum();
    assert!(change > 10, "tangential and centripetal acceleration show: {static_g:?} -> {moving:?}");
}

#[test]
fn a_stuck_cell_reads_full_scale_and_a_frozen_one_never_changes() {
    use skind_tools::skinsim::{CellFault, FaultKind, SimOptions, SkinSim};
    let config = minimal();
    let opts = SimOptions {
        seed: 2,
        mode: Some(SkinMode::Data),
        cell_faults: vec![
            CellFault { cell: 2, kind: FaultKind::StuckMax, start: 0.0 },
            CellFault { cell: 3, kind: FaultKind::Frozen, start: 0.0 },
            CellFault { cell: 4, kind: FaultKind::Dead, start: 0.5 },
        ],
        ..Default::default()
    };
    let mut sim = SkinSim::new(&config, Scenario::idle(), opts).unwrap();
    let mut out = Outbox::new();
    let mut frozen = None;
    let mut cell4_after = 0;
    let mut statuses = Vec::new();
    for k in 0..250u64 {
        out.clear();
        sim.step_scripted(k * 4_000_000, &mut out);
        assert_eq!(sim.last_sample(2).unwrap().force, [1023; 3]);
        assert_eq!(sim.last_sample(2).unwrap().proximity, 65535);
        let s3 = sim.last_sample(3).unwrap();
        assert_eq!(*frozen.get_or_insert(s3), s3);
        for (_, f) in out.iter() {
            for r in skin_protocol::decode(f).unwrap().1 {
                match r {
                    skin_protocol::Record::Data(s) if s.cell == 4 && k * 4 >= 500 => cell4_after += 1,
                    skin_protocol::Record::Status(s) => statuses.push(s),
                    _ => {}
                }
            }
        }
    }
    assert_eq!(cell4_after, 0, "a dead cell sends nothing");
    assert_eq!(statuses.first().unwrap().cells_online, 4);
    assert_eq!(statuses.last().unwrap().cells_online, 3);
    assert!(statuses.last().unwrap().health.contains(skin_protocol::Health::CELLS_MISSING));
}
