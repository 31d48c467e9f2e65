//! Costs of the operations parts on the daemon's paths: the control thread's per-tick parameter
//! poll, the noise collector's per-sample update (ingress, only while tuning), and building a noise
//! report (socket side).

use std::hint::black_box;
use std::sync::Arc;

use criterion::{Criterion, criterion_group, criterion_main};
use skind::calibration::NoiseCollector;
use skind::control_socket::{BaselineReader, BaselineSlot, Params, ParamsReader, ParamsSlot};
use skind::skin::{Gains, Thresholds};

fn params() -> Params {
    Params {
        thresholds: Thresholds { f_c_th: 0.015, f_p_th: 0.05, f_z_th: 0.2, f_z_e_th: 0.05, q_e_th: 0.0005 },
        gains: Gains { alpha_c: 40.0, alpha_p: 5.0 },
    }
}

fn bench(c: &mut Criterion) {
    let slot = Arc::new(ParamsSlot::new(params()));
    let mut reader = ParamsReader::new(slot.clone());
    c.bench_function("params_poll_unchanged", |b| b.iter(|| black_box(reader.poll())));
    let mut k = 0.0;
    c.bench_function("params_publish_then_poll", |b| {
        b.iter(|| {
            k += 1.0;
            let mut p = params();
            p.thresholds.f_c_th = k;
            slot.publish(p);
            black_box(reader.poll())
        })
    });

    let ids: Vec<u16> = (1..=253).collect();
    let bslot = Arc::new(BaselineSlot::new(&ids, &vec![[0.004; 4]; 253]));
    let mut breader = BaselineReader::new(bslot.clone());
    c.bench_function("baselines_poll_unchanged_253", |b| b.iter(|| black_box(breader.poll())));

    let mut col = NoiseCollector::new(&ids);
    let mut x = 0u16;
    c.bench_function("noise_push_253_cells", |b| {
        b.iter(|| {
            x = x.wrapping_add(1);
            for i in 0..253 {
                col.push(i, [4 + (x & 3), 4, 5 - (x & 1), 600 + (x & 31)]);
            }
        })
    });
    c.bench_function("noise_report_253_no_hist", |b| b.iter(|| black_box(col.report(true, 1.0, false))));
    c.bench_function("noise_report_253_hist_json", |b| {
        b.iter(|| black_box(serde_json::to_vec(&col.report(true, 1.0, true)).unwrap().len()))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
