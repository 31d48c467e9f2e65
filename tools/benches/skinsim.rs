//! skin-sim core speed: one 4 ms step of every cell (data mode) for 253 and 1260 cells, and event
//! mode during paper-push. `cargo bench -p skind-tools --bench skinsim -- --warm-up-time 1 --measurement-time 3`
use std::path::PathBuf;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use skind::config::Config;
use skind::skin::SkinMode;
use skind_tools::skinsim::{Outbox, Scenario, SimOptions, SkinSim};

fn repo(p: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
}

fn config_with(n: usize) -> Config {
    let config = skind::config::load(repo("config/tomm-right-arm.toml")).expect("config");
    if n == config.skin().cells.len() {
        return config;
    }
    config.with_cells(skind_tools::layout::dense_arm(n)).expect("a dense layout is a valid cell table")
}

fn bench(c: &mut Criterion) {
    // The paper-push object held where it pushes hardest (15 mm into the forearm).
    let press = Scenario::parse(
        r#"
        [robot]
        q = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
        [[object]]
        radius = 0.05
        anchor_link = 3
        stiffness = 1000.0
        [[object.waypoint]]
        t = 0.0
        p = [0.0825, 0.0, 0.096]
        "#,
    )
    .expect("scenario");
    let stress = Scenario::load(repo("config/scenarios/full-body-stress.toml")).expect("scenario");
    let mut g = c.benchmark_group("skinsim_step_4ms");
    for (n, mode, scenario, label) in [
        (253, SkinMode::Data, &press, "253_data_push"),
        (1260, SkinMode::Data, &press, "1260_data_push"),
        (1260, SkinMode::Data, &stress, "1260_data_stress"),
        (1260, SkinMode::Event, &stress, "1260_event_stress"),
    ] {
        let config = config_with(n);
        let opts = SimOptions { seed: 1, mode: Some(mode), ..Default::default() };
        let mut sim = SkinSim::new(&config, scenario.clone(), opts).unwrap();
        let mut out = Outbox::new();
        let mut t = 0u64;
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(label, |b| {
            b.iter(|| {
                out.clear();
                sim.step_scripted(t, &mut out);
                t += 4_000_000;
                out.len()
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
