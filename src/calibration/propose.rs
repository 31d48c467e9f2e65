//! From noise statistics to baselines, Alg. 1 thresholds and broken-cell flags (rule: see the
//! module docs of [`super`]).

use serde::{Deserialize, Serialize};

use super::collector::{CellNoise, FC_SUM, NoiseReport, PROXIMITY, TOUCHED_FRACTION};
use super::{FORCE_FULL_SCALE, PROXIMITY_FULL_SCALE};
use crate::skin::MAX_EVENT_DELTA_FORCE;

/// Parameters of the proposal rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rule {
    /// Added to every cell's force noise before the maximum [counts of the force sum].
    pub margin_force_counts: f64,
    /// Added to every cell's proximity noise [proximity counts].
    pub margin_proximity_counts: f64,
    /// Smallest noise a cell is credited with [counts] (iCub: at least 1).
    pub min_noise_counts: f64,
    /// A channel with more than this fraction of its samples at 0 or at full scale is saturated.
    pub saturated_fraction: f64,
    /// Fewer samples than this per cell is flagged (the cell dropped samples).
    pub min_samples: u64,
}

impl Default for Rule {
    fn default() -> Self {
        Self {
            margin_force_counts: 2.0,
            margin_proximity_counts: 64.0,
            min_noise_counts: 1.0,
            saturated_fraction: 0.5,
            min_samples: 100,
        }
    }
}

/// Which rail a saturated channel sits on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rail {
    Zero,
    FullScale,
}

/// Something wrong with a cell. Channels: 0-2 force, 3 proximity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "flag", rename_all = "snake_case")]
pub enum CellFlag {
    /// No sample at all during the collection.
    Silent,
    /// Every sample of the channel had the same value: stuck, no noise.
    Stuck { channel: u8 },
    /// Most samples of the channel at 0 or at full scale.
    Saturated { channel: u8, rail: Rail },
    /// Fewer samples than [`Rule::min_samples`] (a warning; the cell still counts).
    FewSamples { n: u64 },
    /// More than 5 % of the channel's samples lie outside its noise window (above it: a touch
    /// during the collection; below it: a touch at its start, on which the window was placed):
    /// touched (or moving), so its noise and its mean are unknown. Excluded like a broken cell: its touch must
    /// not become the whole skin's threshold. Collect again with nothing touching the skin.
    Touched { channel: u8 },
}

impl CellFlag {
    /// Broken cells are excluded from the threshold maxima and get no new baseline.
    pub fn is_broken(&self) -> bool {
        !matches!(self, CellFlag::FewSamples { .. })
    }
}

impl std::fmt::Display for CellFlag {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ch = |c: u8| if usize::from(c) == PROXIMITY { "proximity".to_string() } else { format!("force{}", c + 1) };
        match *self {
            CellFlag::Silent => write!(f, "silent"),
            CellFlag::Stuck { channel } => write!(f, "stuck {}", ch(channel)),
            CellFlag::Saturated { channel, rail: Rail::Zero } => write!(f, "{} at 0", ch(channel)),
            CellFlag::Saturated { channel, rail: Rail::FullScale } => write!(f, "{} at full scale", ch(channel)),
            CellFlag::FewSamples { n } => write!(f, "only {n} samples"),
            CellFlag::Touched { channel } => write!(f, "{} touched during the collection", ch(channel)),
        }
    }
}

/// The proposal for one cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CellProposal {
    pub id: u16,
    pub samples: u64,
    /// Proposed `baseline` [force1, force2, force3, proximity], normalised (mean / full scale).
    pub baseline: [f64; 4],
    /// d_i: the cell's force-sum noise above its baseline, scaled [counts].
    pub force_noise: f64,
    /// The cell's proximity noise above its baseline, scaled [counts].
    pub proximity_noise: f64,
    /// Largest swing (max - min) of one force channel during the collection [raw counts]: what
    /// a send-on-delta threshold must exceed for an idle cell to send no force event.
    #[serde(default)]
    pub force_swing: u32,
    /// The same for the proximity channel [raw counts].
    #[serde(default)]
    pub proximity_swing: u32,
    /// The largest of the cell's three force scales, and its proximity scale (from the cell
    /// table).
    #[serde(default = "one")]
    pub force_scale: f64,
    #[serde(default = "one")]
    pub proximity_scale: f64,
    pub flags: Vec<CellFlag>,
}

impl CellProposal {
    pub fn is_broken(&self) -> bool {
        self.flags.iter().any(CellFlag::is_broken)
    }
}

/// The whole proposal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    /// Proposed F_c,th of Alg. 1 (normalised force); `None` when no cell is healthy.
    pub f_c_th: Option<f64>,
    /// Proposed F_p,th of Alg. 1 (normalised proximity); `None` when no cell is healthy.
    pub f_p_th: Option<f64>,
    /// Proposed `[skin] event_delta_force`: the largest force swing of a healthy cell's noise, at
    /// least 1 count, so that an idle skin sends no force event (event mode's idle cost).
    #[serde(default)]
    pub event_delta_force: Option<u16>,
    /// Proposed `[skin] event_delta_proximity`, likewise.
    #[serde(default)]
    pub event_delta_proximity: Option<u16>,
    pub rule: Rule,
    pub cells: Vec<CellProposal>,
}

impl Proposal {
    pub fn broken(&self) -> impl Iterator<Item = &CellProposal> {
        self.cells.iter().filter(|c| c.is_broken())
    }
}

/// Applies the rule to a report. `scale(id)` gives a cell's per-channel `scale` from the cell
/// table (`[1.0; 4]` when unknown).
pub fn propose(report: &NoiseReport, rule: &Rule, scale: impl Fn(u16) -> [f64; 4]) -> Proposal {
    let cells: Vec<CellProposal> = report.cells.iter().map(|c| cell(c, rule, scale(c.id))).collect();
    let healthy = || cells.iter().filter(|c| !c.is_broken());
    let max = |it: &mut dyn Iterator<Item = f64>| it.fold(None, |m: Option<f64>, x| Some(m.map_or(x, |m| m.max(x))));
    // Send-on-delta sends when a channel moved by more than the threshold from the value it last
    // sent; an idle channel moves at most its noise's swing.
    let delta = |swing: u32| u16::try_from(swing.max(1)).unwrap_or(u16::MAX);
    let event_delta_force = healthy().map(|c| delta(c.force_swing).min(MAX_EVENT_DELTA_FORCE)).max();
    let event_delta_proximity = healthy().map(|c| delta(c.proximity_swing)).max();
    // A release that fades out slowly can leave each channel's last sent value up to D above
    // its idle value for good (the box sends nothing more, and keyframes repeat the last sent
    // values: SPEC 4.4). Event mode then holds that residual as the cell's reading, so the
    // thresholds must lie above it: F_c,th above three force channels' D, F_p,th above the
    // proximity D, each times the cell's scale.
    let residual_force = |c: &CellProposal| f64::from(event_delta_force.unwrap_or(0)) * 3.0 * c.force_scale;
    let residual_proximity = |c: &CellProposal| f64::from(event_delta_proximity.unwrap_or(0)) * c.proximity_scale;
    let f_c_th = max(&mut healthy().map(|c| {
        (c.force_noise + rule.margin_force_counts).max(residual_force(c) + rule.margin_force_counts) / FORCE_FULL_SCALE
    }));
    let f_p_th = max(&mut healthy().map(|c| {
        (c.proximity_noise + rule.margin_proximity_counts).max(residual_proximity(c) + rule.margin_proximity_counts)
            / PROXIMITY_FULL_SCALE
    }));
    Proposal { f_c_th, f_p_th, event_delta_force, event_delta_proximity, rule: *rule, cells }
}

fn cell(c: &CellNoise, rule: &Rule, scale: [f64; 4]) -> CellProposal {
    let mut flags = Vec::new();
    let n = c.channels.first().map_or(0, |ch| ch.n);
    let well_formed = c.channels.len() > FC_SUM;
    if n == 0 || !well_formed {
        flags.push(CellFlag::Silent);
    } else {
        for (k, ch) in c.channels.iter().enumerate() {
            // A touched force sum shows on its first force channel when no channel shows it.
            let k = if k == FC_SUM { 0 } else { k as u8 };
            let touched = ch.outside > TOUCHED_FRACTION || ch.p95.is_none();
            if ch.n > 0 && touched && !flags.contains(&CellFlag::Touched { channel: k }) {
                flags.push(CellFlag::Touched { channel: k });
            }
        }
        for (k, ch) in c.channels[..=PROXIMITY].iter().enumerate() {
            let limit = rule.saturated_fraction * ch.n as f64;
            if ch.at_zero as f64 > limit {
                flags.push(CellFlag::Saturated { channel: k as u8, rail: Rail::Zero });
            } else if ch.at_full_scale as f64 > limit {
                flags.push(CellFlag::Saturated { channel: k as u8, rail: Rail::FullScale });
            } else if ch.n > 1 && ch.min == ch.max {
                flags.push(CellFlag::Stuck { channel: k as u8 });
            }
        }
        if n < rule.min_samples {
            flags.push(CellFlag::FewSamples { n });
        }
    }
    let mut baseline = [0.0; 4];
    let (mut force_noise, mut proximity_noise) = (0.0, 0.0);
    let (mut force_swing, mut proximity_swing) = (0, 0);
    if well_formed && n > 0 {
        // The noise's swing: the samples inside the histogram's window (a touch or a glitch
        // outside it must not set the whole skin's event threshold).
        // (A report without spans, from an older daemon, falls back to max - min.)
        let swing = |ch: &super::collector::ChannelStats| match (ch.span, ch.outside) {
            (Some((lo, hi)), _) => hi.saturating_sub(lo),
            (None, outside) if outside > 0.0 => 0, // nothing in the window: a touched cell anyway
            (None, _) => ch.max.saturating_sub(ch.min),
        };
        force_swing = c.channels[..3].iter().map(swing).max().unwrap_or(0);
        proximity_swing = swing(&c.channels[PROXIMITY]);
        for k in 0..4 {
            let fs = if k == PROXIMITY { PROXIMITY_FULL_SCALE } else { FORCE_FULL_SCALE };
            baseline[k] = c.channels[k].mean / fs;
        }
        // Noise above the baseline: P95 - mean, at least min_noise, times the channel scale.
        let above = |k: usize| {
            let ch = &c.channels[k];
            (ch.p95.unwrap_or(ch.mean) - ch.mean).max(rule.min_noise_counts)
        };
        let force_scale = scale[..3].iter().fold(0.0f64, |m, &s| m.max(s.abs()));
        force_noise = above(FC_SUM) * force_scale;
        proximity_noise = above(PROXIMITY) * scale[3].abs();
    }
    let force_scale = scale[..3].iter().fold(0.0f64, |m, &s| m.max(s.abs()));
    CellProposal {
        id: c.id,
        samples: n,
        baseline,
        force_noise,
        proximity_noise,
        force_swing,
        proximity_swing,
        force_scale,
        proximity_scale: scale[3].abs(),
        flags,
    }
}

fn one() -> f64 {
    1.0
}

#[cfg(test)]
mod tests {
    use super::super::NoiseCollector;
    use super::*;

    /// Deterministic noise: xorshift64* and a sum of four uniforms (roughly Gaussian).
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        }
        /// Zero mean, standard deviation `sigma`.
        fn gauss(&mut self, sigma: f64) -> f64 {
            let s: f64 = (0..4).map(|_| self.uniform()).sum::<f64>() - 2.0;
            s * sigma * 3f64.sqrt()
        }
    }

    const STUCK: usize = 5;
    const SATURATED: usize = 9;
    const CELLS: usize = 20;
    const SAMPLES: usize = 1250; // 5 s at 250 Hz

    /// An idle skin: cell i has force baselines 3 + i % 4 counts, noise sigma 0.6 + 0.1 (i % 7)
    /// counts, proximity around 600 counts with sigma 20. Cell STUCK repeats one value; cell
    /// SATURATED has force 2 at full scale.
    fn sample(noise: &mut Noise, i: usize) -> [u16; 4] {
        if i == STUCK {
            return [4, 4, 4, 612];
        }
        let sigma = 0.6 + 0.1 * (i % 7) as f64;
        let b = 3.0 + (i % 4) as f64;
        let f = |n: &mut Noise| (b + n.gauss(sigma)).round().clamp(0.0, 1023.0) as u16;
        let mut s = [f(noise), f(noise), f(noise), (600.0 + noise.gauss(20.0)).round() as u16];
        if i == SATURATED {
            s[1] = 1023;
        }
        s
    }

    fn collect(seed: u64) -> NoiseReport {
        let ids: Vec<u16> = (1..=CELLS as u16).collect();
        let mut c = NoiseCollector::new(&ids);
        let mut noise = Noise(seed);
        for _ in 0..SAMPLES {
            for i in 0..CELLS {
                c.push(i, sample(&mut noise, i));
            }
        }
        c.report(false, 5.0, false)
    }

    #[test]
    fn stuck_and_saturated_cells_are_flagged_and_thresholds_clear_every_cells_noise() {
        let report = collect(0x9E37_79B9_7F4A_7C15);
        let p = propose(&report, &Rule::default(), |_| [1.0; 4]);
        let broken: Vec<(u16, Vec<CellFlag>)> = p.broken().map(|c| (c.id, c.flags.clone())).collect();
        assert_eq!(
            broken,
            vec![
                (
                    STUCK as u16 + 1,
                    vec![
                        CellFlag::Stuck { channel: 0 },
                        CellFlag::Stuck { channel: 1 },
                        CellFlag::Stuck { channel: 2 },
                        CellFlag::Stuck { channel: 3 }
                    ]
                ),
                (SATURATED as u16 + 1, vec![CellFlag::Saturated { channel: 1, rail: Rail::FullScale }]),
            ]
        );
        let f_c_th = p.f_c_th.unwrap();
        let f_p_th = p.f_p_th.unwrap();
        // Baselines are the means, normalised.
        let c0 = &report.cells[0].channels;
        assert!((p.cells[0].baseline[0] - c0[0].mean / 1024.0).abs() < 1e-15);
        assert!((p.cells[0].baseline[3] - c0[3].mean / 65536.0).abs() < 1e-15);

        // Second pass over the same stream with the proposed baselines through Alg. 1 lines 1-6:
        // a healthy idle cell exceeds F_c,th / F_p,th in well under 5 % of its samples.
        let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
        let mut over = [[0usize; 2]; CELLS];
        for _ in 0..SAMPLES {
            for i in 0..CELLS {
                let s = sample(&mut noise, i);
                let b = p.cells[i].baseline;
                let f_c: f64 = (0..3).map(|k| f64::from(s[k]) / 1024.0 - b[k]).sum();
                let f_p = f64::from(s[3]) / 65536.0 - b[3];
                over[i][0] += usize::from(f_c >= f_c_th);
                over[i][1] += usize::from(f_p >= f_p_th);
            }
        }
        for (i, c) in p.cells.iter().enumerate() {
            if c.is_broken() {
                continue;
            }
            let fc = &report.cells[i].channels[FC_SUM];
            assert!(f_c_th * 1024.0 > fc.p95.unwrap() - fc.mean, "cell {}: F_c,th below its P95", c.id);
            let pr = &report.cells[i].channels[PROXIMITY];
            assert!(f_p_th * 65536.0 > pr.p95.unwrap() - pr.mean, "cell {}", c.id);
            assert!(over[i][0] * 100 < SAMPLES * 5, "cell {}: F_c over threshold in {} samples", c.id, over[i][0]);
            assert!(over[i][1] * 100 < SAMPLES * 5, "cell {}: F_p over threshold in {}", c.id, over[i][1]);
        }
        // The noisiest healthy cells (sigma 1.2) have about 1.645 * sqrt(3) * 1.2 counts of sum
        // noise; the residual of send-on-delta (three channels' swing of about 8 counts) lies
        // above it and sets F_c,th.
        let residual = 3.0 * f64::from(p.event_delta_force.unwrap());
        assert!((f_c_th * 1024.0 - (residual + 2.0)).abs() < 1e-9, "F_c,th = {} counts", f_c_th * 1024.0);
        assert!(residual > 9.0, "{residual}");
    }

    /// Event mode's send-on-delta thresholds: replayed through the boxes' rule (send when a
    /// channel moved by more than the threshold from the value last sent), the same idle stream
    /// sends almost no event from a healthy cell (the swing leaves the 0.5 % most extreme
    /// samples at each end out, so that a brush cannot set it: those may send one now and then);
    /// broken cells do not count.
    #[test]
    fn event_deltas_keep_an_idle_skin_silent() {
        let report = collect(0x9E37_79B9_7F4A_7C15);
        let p = propose(&report, &Rule::default(), |_| [1.0; 4]);
        let (force, proximity) = (p.event_delta_force.unwrap(), p.event_delta_proximity.unwrap());
        let healthy = || report.cells.iter().zip(&p.cells).filter(|(_, c)| !c.is_broken());
        let widest = |k: usize| healthy().map(|(r, _)| r.channels[k].max - r.channels[k].min).max().unwrap();
        // The trimmed swing: at most the whole one (up to a bin wider on each side for
        // proximity's 16-count bins), and not much less.
        let whole = (0..3).map(widest).max().unwrap();
        assert!((whole.saturating_sub(3)..=whole).contains(&u32::from(force)), "{force} of {whole}");
        let w = crate::calibration::PROXIMITY_BIN_WIDTH;
        assert!(u32::from(proximity) <= widest(PROXIMITY) + 2 * (w - 1), "{proximity}");
        // Gaussian noise of sigma 0.6-1.2 counts swings a few counts; proximity's sigma 20 about
        // a hundred and fifty.
        assert!((4..=12).contains(&force), "{force}");
        assert!((100..=250).contains(&proximity), "{proximity}");

        let mut noise = Noise(0x9E37_79B9_7F4A_7C15);
        let mut last: Vec<Option<[u16; 4]>> = vec![None; CELLS];
        let mut events = [0usize; CELLS];
        for _ in 0..SAMPLES {
            for i in 0..CELLS {
                let s = sample(&mut noise, i);
                let sent = last[i].get_or_insert(s);
                for k in 0..4 {
                    let th = if k == PROXIMITY { proximity } else { force };
                    if s[k].abs_diff(sent[k]) > th {
                        events[i] += 1;
                        sent[k] = s[k];
                    }
                }
            }
        }
        for (i, c) in p.cells.iter().enumerate() {
            if !c.is_broken() {
                // At most one sample in 500 (of 4 channels): 0.5 events a second at 250 Hz.
                assert!(events[i] * 500 <= SAMPLES, "cell {} sent {} events when idle", c.id, events[i]);
            }
        }
        let total: usize = p.cells.iter().zip(&events).filter(|(c, _)| !c.is_broken()).map(|(_, e)| e).sum();
        eprintln!("idle events of {} healthy cells in {SAMPLES} samples: {total}", CELLS - 2);
        // The saturated cell's rail is no swing, and the stuck cell's none: both broken anyway.
        assert_eq!(p.cells[STUCK].force_swing, 0);
    }

    /// Four idle cells (force around 4 counts, noise sigma 0.6, cell 4 sigma 1.2) for 1250
    /// samples; `edit(cell, k, sample)` may change a sample before it is collected.
    fn collect_idle(edit: impl Fn(usize, usize, &mut [u16; 4])) -> NoiseReport {
        let mut c = NoiseCollector::new(&[1, 2, 3, 4]);
        let mut noise = Noise(0x51_7CC1_B727_220A);
        for k in 0..SAMPLES {
            for i in 0..4 {
                let sigma = if i == 3 { 1.2 } else { 0.6 };
                let f = |n: &mut Noise| (4.0 + n.gauss(sigma)).round().clamp(0.0, 1023.0) as u16;
                let mut s = [f(&mut noise), f(&mut noise), f(&mut noise), (700.0 + noise.gauss(20.0)).round() as u16];
                edit(i, k, &mut s);
                c.push(i, s);
            }
        }
        c.report(false, 5.0, false)
    }

    /// [`collect_idle`] where `touch(cell, k)` replaces a sample's forces with 300 counts each.
    fn collect_touched(touch: impl Fn(usize, usize) -> bool) -> NoiseReport {
        collect_idle(|i, k, s| {
            if touch(i, k) {
                s[..3].copy_from_slice(&[300, 300, 300]);
            }
        })
    }

    /// A hand still on one cell for the first 17 samples (68 ms) placed that cell's window on the
    /// touch: every idle sample after it fell below the window, the touch stood in for its P95 and
    /// became the whole skin's F_c,th (0.86 instead of 0.02: a blind skin). The cell is now
    /// flagged as touched and left out; the proposal is the one the other cells give.
    #[test]
    fn a_cell_touched_at_the_start_is_flagged_and_does_not_blind_the_skin() {
        let clean = propose(&collect_touched(|_, _| false), &Rule::default(), |_| [1.0; 4]);
        let report = collect_touched(|i, k| i == 0 && k < 17);
        let p = propose(&report, &Rule::default(), |_| [1.0; 4]);
        assert_eq!(
            p.cells[0].flags,
            vec![CellFlag::Touched { channel: 0 }, CellFlag::Touched { channel: 1 }, CellFlag::Touched { channel: 2 }]
        );
        assert_eq!(p.broken().count(), 1);
        assert!(p.cells[1..].iter().all(|c| c.flags.is_empty()));
        // Cell 4 (the noisiest) sets both proposals.
        assert_eq!((p.f_c_th, p.event_delta_force), (clean.f_c_th, clean.event_delta_force));
        assert!(p.f_c_th.unwrap() < 0.05, "{:?}", p.f_c_th);
    }

    /// A hand still on a cell for the first 400 ms (100 samples): the window sits on the touch,
    /// the P95 is the touch's (known: the idle samples below the window are only 92 %), and that
    /// cell made F_c,th 0.8. 92 % of its samples outside the window flag it.
    #[test]
    fn a_cell_touched_for_the_first_400_ms_is_flagged_too() {
        let clean = propose(&collect_touched(|_, _| false), &Rule::default(), |_| [1.0; 4]);
        let p = propose(&collect_touched(|i, k| i == 0 && k < 100), &Rule::default(), |_| [1.0; 4]);
        assert!(p.cells[0].flags.contains(&CellFlag::Touched { channel: 0 }), "{:?}", p.cells[0].flags);
        assert_eq!((p.f_c_th, p.event_delta_force), (clean.f_c_th, clean.event_delta_force));
    }

    /// A brush of 40 ms (10 samples of 300 counts: outside the window, under the 5 % that flag a
    /// cell) made the trimmed span, counted over every sample, unknown; the swing fell back to
    /// max - min and the event delta became 298, F_c,th 0.88. The span is of the in-window samples.
    #[test]
    fn a_short_touch_outside_the_window_does_not_set_the_swing() {
        let clean = propose(&collect_touched(|_, _| false), &Rule::default(), |_| [1.0; 4]);
        for samples in [10, 20, 62] {
            let touched = collect_touched(|i, k| i == 0 && (600..600 + samples).contains(&k));
            let p = propose(&touched, &Rule::default(), |_| [1.0; 4]);
            assert!(p.cells.iter().all(|c| c.flags.is_empty()), "{samples} samples: {:?}", p.cells[0].flags);
            assert_eq!((p.event_delta_force, p.f_c_th), (clean.event_delta_force, clean.f_c_th), "{samples} samples");
        }
    }

    /// A brush of 150 counts on one channel for three samples stays inside the noise window
    /// (191 counts above the median): with the whole in-window range as the swing, D_f became 150
    /// and the residual bound made F_c,th 0.44 (18 N at alpha_c 40). The swing leaves 0.5 % of the
    /// samples out at each end: the brush does not count.
    #[test]
    fn a_brief_brush_inside_the_window_does_not_set_the_swing() {
        let clean = propose(&collect_touched(|_, _| false), &Rule::default(), |_| [1.0; 4]);
        let report = collect_idle(|i, k, s| {
            if i == 0 && (600..603).contains(&k) {
                s[1] = 154;
            }
        });
        let p = propose(&report, &Rule::default(), |_| [1.0; 4]);
        assert!(p.cells.iter().all(|c| c.flags.is_empty()), "three samples are not a touched cell");
        assert_eq!((p.event_delta_force, p.f_c_th), (clean.event_delta_force, clean.f_c_th));
        assert!(p.f_c_th.unwrap() < 0.05, "{:?}", p.f_c_th);
    }

    /// One touched sample in the middle of the collection used to set every box's force
    /// send-on-delta threshold to the touch's size (298 counts: event mode blind to a moderate
    /// touch). The swing is now the noise's: the samples inside the histogram's window.
    #[test]
    fn one_touched_sample_does_not_set_the_event_delta() {
        let clean = propose(&collect_touched(|_, _| false), &Rule::default(), |_| [1.0; 4]);
        let p = propose(&collect_touched(|i, k| i == 0 && k == 600), &Rule::default(), |_| [1.0; 4]);
        assert!(p.cells.iter().all(|c| c.flags.is_empty()), "one sample in 1250 is not a touched cell");
        assert_eq!((p.event_delta_force, p.f_c_th), (clean.event_delta_force, clean.f_c_th));
        assert!(clean.event_delta_force.unwrap() < 12, "{:?}", clean.event_delta_force);
    }

    /// Event mode keeps a cell's last sent values: a release that fades out slowly can leave each
    /// channel up to D above its idle value for good (the box sends no more, and keyframes repeat
    /// the last sent values). With the proposed thresholds that residual never reaches F_c,th or
    /// F_p,th, so Alg. 1 gives the cell no force: it cannot stay active after a release.
    #[test]
    fn the_residual_a_release_can_leave_in_event_mode_lies_below_the_thresholds() {
        for (seed_touch, scale) in [(0usize, [1.0; 4]), (1, [1.3, 0.9, 1.0, 2.0]), (2, [0.5; 4])] {
            let p = propose(&collect_touched(|i, k| i == seed_touch && k == 100), &Rule::default(), |_| scale);
            let (d_f, d_p) = (f64::from(p.event_delta_force.unwrap()), f64::from(p.event_delta_proximity.unwrap()));
            let worst_force = 3.0 * d_f * scale[..3].iter().fold(0.0f64, |m, s| m.max(*s)) / FORCE_FULL_SCALE;
            let worst_proximity = d_p * scale[3] / PROXIMITY_FULL_SCALE;
            assert!(worst_force < p.f_c_th.unwrap(), "{worst_force} >= F_c,th {:?}", p.f_c_th);
            assert!(worst_proximity < p.f_p_th.unwrap(), "{worst_proximity} >= F_p,th {:?}", p.f_p_th);
        }
    }

    #[test]
    fn scales_and_rule_parameters_enter_the_thresholds() {
        let report = collect(42);
        let base = propose(&report, &Rule::default(), |_| [1.0; 4]);
        let doubled = propose(&report, &Rule::default(), |_| [2.0, 1.0, 1.0, 2.0]);
        let m = Rule::default().margin_force_counts;
        let noisiest = base.cells.iter().filter(|c| !c.is_broken()).map(|c| c.force_noise).fold(0.0, f64::max);
        // The larger of the noise and the residual send-on-delta can leave on three channels.
        let d = f64::from(base.event_delta_force.unwrap());
        assert_eq!(base.event_delta_force, doubled.event_delta_force, "the deltas are in raw counts");
        assert!((base.f_c_th.unwrap() * 1024.0 - (noisiest + m).max(3.0 * d + m)).abs() < 1e-9);
        assert!((doubled.f_c_th.unwrap() * 1024.0 - (2.0 * noisiest + m).max(2.0 * 3.0 * d + m)).abs() < 1e-9);
        let wide = propose(&report, &Rule { margin_force_counts: 10.0, ..Rule::default() }, |_| [1.0; 4]);
        assert!((wide.f_c_th.unwrap() - base.f_c_th.unwrap() - 8.0 / 1024.0).abs() < 1e-12);
    }

    #[test]
    fn no_healthy_cell_means_no_threshold_and_silent_cells_are_flagged() {
        let c = NoiseCollector::new(&[1, 2]);
        let p = propose(&c.report(false, 0.0, false), &Rule::default(), |_| [1.0; 4]);
        assert_eq!((p.f_c_th, p.f_p_th), (None, None));
        assert!(p.cells.iter().all(|c| c.flags == vec![CellFlag::Silent]));
        let mut c = NoiseCollector::new(&[1]);
        for i in 0..10u16 {
            c.push(0, [3 + i % 2, 4, 5 - i % 2, 600 + i]);
        }
        let p = propose(&c.report(false, 0.0, false), &Rule::default(), |_| [1.0; 4]);
        assert_eq!(p.cells[0].flags, vec![CellFlag::Stuck { channel: 1 }, CellFlag::FewSamples { n: 10 }]);
    }

    /// One glitch as the first sample of a collection (the operator's hand just leaving the skin)
    /// used to anchor the histogram window above every later sample: the 95th percentile fell
    /// below the window, was reported as the maximum (the glitch, 900 counts), and that one cell
    /// drove the proposed F_c,th to ~0.87, blinding the skin after `skinctl tune --apply`. The
    /// window is now placed at the median of the first 32 samples and the glitch is an overflow:
    /// the proposal is the one without the glitch.
    #[test]
    fn a_first_sample_glitch_does_not_blow_up_the_proposed_threshold() {
        let collect = |glitch: bool| {
            let mut c = NoiseCollector::new(&[1, 2]);
            if glitch {
                c.push(0, [300, 300, 300, 700]);
            }
            for k in 0..1250u32 {
                let f = 4 + (k % 3) as u16;
                c.push(0, [f, f, f + 1, 700 + (k % 20) as u16]);
                c.push(1, [f, f + 1, f, 700 + (k % 20) as u16]);
            }
            c.report(false, 5.0, false)
        };
        let (glitched, clean) = (collect(true), collect(false));
        let p95 = glitched.cells[0].channels[FC_SUM].p95.unwrap();
        assert_eq!(p95, 19.0, "1250 of its 1251 force sums are 13, 16 or 19 counts");
        let p = propose(&glitched, &Rule::default(), |_| [1.0; 4]);
        let f_c_th = p.f_c_th.unwrap();
        assert!(f_c_th < 0.05, "F_c,th proposed {f_c_th} ({:.0} counts)", f_c_th * 1024.0);
        assert_eq!(p.f_c_th, propose(&clean, &Rule::default(), |_| [1.0; 4]).f_c_th);
    }
}
