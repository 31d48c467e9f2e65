//! skind's dynamics against golden values from Pinocchio (tools/golden/dynamics_golden.py,
//! committed as tests/data/dynamics_golden.json; no Python needed here).
#![allow(clippy::needless_range_loop)] // joint-indexed math

use serde_json::Value;
use skind::model::RobotModel;
use skind::model::dynamics::{Dynamics, JointVec};

fn vec6(v: &Value) -> JointVec {
    let a = v.as_array().expect("array");
    assert_eq!(a.len(), 6);
    core::array::from_fn(|i| a[i].as_f64().expect("number"))
}

fn golden() -> Value {
    let text = std::fs::read_to_string("tests/data/dynamics_golden.json").expect("golden file");
    serde_json::from_str(&text).expect("golden JSON")
}

fn close(what: &str, got: f64, want: f64) {
    let tol = 1e-9 * (1.0 + want.abs());
    assert!((got - want).abs() < tol, "{what}: skind {got} pinocchio {want}");
}

#[test]
fn golden_model_data_is_the_built_in_model() {
    for m in golden()["models"].as_array().unwrap() {
        let robot = match m["name"].as_str().unwrap() {
            "ur5" => RobotModel::ur5(),
            "ur5e" => RobotModel::ur5e(),
            other => panic!("unknown model {other}"),
        };
        for (l, dh) in m["dh"].as_array().unwrap().iter().enumerate() {
            close("a", robot.dh[l].a, dh["a"].as_f64().unwrap());
            close("d", robot.dh[l].d, dh["d"].as_f64().unwrap());
            close("alpha", robot.dh[l].alpha, dh["alpha"].as_f64().unwrap());
        }
        for (l, link) in m["links"].as_array().unwrap().iter().enumerate() {
            close("mass", robot.links[l].mass, link["mass"].as_f64().unwrap());
            for (k, v) in link["com"].as_array().unwrap().iter().enumerate() {
                close("com", robot.links[l].com[k], v.as_f64().unwrap());
            }
            for (k, v) in link["inertia"].as_array().unwrap().iter().enumerate() {
                close("inertia", robot.links[l].inertia[k], v.as_f64().unwrap());
            }
        }
    }
}

#[test]
fn m_c_g_tau_match_pinocchio() {
    let g = golden();
    let mut n = 0;
    for m in g["models"].as_array().unwrap() {
        let robot = if m["name"] == "ur5" { RobotModel::ur5() } else { RobotModel::ur5e() };
        let d = Dynamics::new(&robot);
        for s in m["samples"].as_array().unwrap() {
            let (q, qd, qdd) = (vec6(&s["q"]), vec6(&s["qd"]), vec6(&s["qdd"]));
            let mm = d.mass_matrix(&q);
            for (i, row) in s["M"].as_array().unwrap().iter().enumerate() {
                let row = vec6(row);
                for j in 0..6 {
                    close(&format!("M[{i},{j}]"), mm[(i, j)], row[j]);
                }
            }
            let (c, gg, tau) = (d.coriolis(&q, &qd), d.gravity_torque(&q), d.inverse_dynamics(&q, &qd, &qdd));
            let (c0, g0, t0) = (vec6(&s["c"]), vec6(&s["g"]), vec6(&s["tau"]));
            for i in 0..6 {
                close(&format!("c[{i}]"), c[i], c0[i]);
                close(&format!("g[{i}]"), gg[i], g0[i]);
                close(&format!("tau[{i}]"), tau[i], t0[i]);
            }
            n += 1;
        }
    }
    assert_eq!(n, 48);
}
