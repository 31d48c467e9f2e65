//! The tunable parameters (thresholds and gains of Alg. 1, 5 and 6) and [`ParamsSlot`], which
//! hands a whole set to the control thread at a tick boundary without tearing.
//!
//! `ParamsSlot` is a sequence lock over seven `AtomicU64` words (the f64 bits). The writer (the
//! control-socket side) makes the sequence odd, stores the words and makes it even again; the
//! reader (the control thread, at the start of a tick) reads the sequence, the words and the
//! sequence again and accepts the copy only when both sequences are equal and even. The reader
//! never blocks, never allocates and gives up after a few attempts (it keeps the previous set and
//! tries again next tick), so a writer preempted mid-write cannot stall the control thread.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering, fence};

use serde::{Deserialize, Serialize};

use crate::config::FusionReach;
use crate::config::ranges::{self, Range};
use crate::config::schema::{GainsDef, ThresholdsDef};
use crate::skin::{Gains, Thresholds};

/// Keys of the parameters as the config file and the control socket name them.
pub const PARAM_KEYS: [&str; 7] = ["f_c_th", "f_p_th", "f_z_th", "f_z_e_th", "q_e_th", "alpha_c", "alpha_p"];
const WORDS: usize = PARAM_KEYS.len();

/// The range of each key of [`PARAM_KEYS`], the same the config file is held to.
const PARAM_RANGES: [&Range; WORDS] = [
    &ranges::F_C_TH,
    &ranges::F_P_TH,
    &ranges::F_Z_TH,
    &ranges::F_Z_E_TH,
    &ranges::Q_E_TH,
    &ranges::ALPHA_C,
    &ranges::ALPHA_P,
];

/// One set of thresholds and gains; always applied as a whole.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    #[serde(with = "ThresholdsDef")]
    pub thresholds: Thresholds,
    #[serde(with = "GainsDef")]
    pub gains: Gains,
}

impl Params {
    /// The config file's section of a key: `thresholds` or `gains`.
    pub fn section(key: &str) -> Option<&'static str> {
        let i = PARAM_KEYS.iter().position(|k| *k == key)?;
        Some(if i < 5 { "thresholds" } else { "gains" })
    }

    pub fn get(&self, key: &str) -> Option<f64> {
        let i = PARAM_KEYS.iter().position(|k| *k == key)?;
        Some(self.to_words()[i])
    }

    /// The parameter a request's key names: the key itself, or written with its section
    /// (`thresholds.f_c_th`, `gains.alpha_c`).
    pub fn key_of(key: &str) -> &str {
        key.strip_prefix("thresholds.").or_else(|| key.strip_prefix("gains.")).unwrap_or(key)
    }

    /// Sets one key after the same check as the config file: inside its range ([`ranges`]).
    pub fn set(&mut self, key: &str, value: f64) -> Result<(), String> {
        let key = Self::key_of(key);
        let Some(i) = PARAM_KEYS.iter().position(|k| *k == key) else {
            return Err(format!("unknown parameter `{key}`; known: {}", PARAM_KEYS.join(", ")));
        };
        check(i, value)?;
        let mut w = self.to_words();
        w[i] = value;
        *self = Self::from_words(w);
        Ok(())
    }

    /// All values checked as the config file checks them (each inside its range).
    pub fn validate(&self) -> Result<(), String> {
        let errors: Vec<String> =
            self.to_words().into_iter().enumerate().filter_map(|(i, v)| check(i, v).err()).collect();
        if errors.is_empty() { Ok(()) } else { Err(errors.join("; ")) }
    }

    /// [`Params::validate`], and Alg. 1's thresholds against what the cells can report
    /// ([`FusionReach`] of the cell table; `None`: no table, no bound).
    pub fn validate_within(&self, reach: Option<&FusionReach>) -> Result<(), String> {
        self.validate()?;
        let errors: Vec<String> =
            reach.into_iter().flat_map(|r| r.check(&self.thresholds)).map(|(k, m)| format!("{k}: {m}")).collect();
        if errors.is_empty() { Ok(()) } else { Err(errors.join("; ")) }
    }

    pub fn to_words(&self) -> [f64; WORDS] {
        let (t, g) = (&self.thresholds, &self.gains);
        [t.f_c_th, t.f_p_th, t.f_z_th, t.f_z_e_th, t.q_e_th, g.alpha_c, g.alpha_p]
    }

    pub fn from_words(w: [f64; WORDS]) -> Self {
        Self {
            thresholds: Thresholds { f_c_th: w[0], f_p_th: w[1], f_z_th: w[2], f_z_e_th: w[3], q_e_th: w[4] },
            gains: Gains { alpha_c: w[5], alpha_p: w[6] },
        }
    }
}

/// Word `i` against its range: `key: ` and the config file's message.
fn check(i: usize, v: f64) -> Result<(), String> {
    PARAM_RANGES[i].check(v).map_err(|m| format!("{}: {m}", PARAM_KEYS[i]))
}

/// The latest published parameter set, versioned. Many readers, writers serialised.
#[derive(Debug)]
pub struct ParamsSlot {
    /// Even: stable; odd: a write is in progress. Version = seq / 2.
    seq: AtomicU64,
    words: [AtomicU64; WORDS],
    writer: Mutex<()>,
}

/// How often a reader retries a copy that a concurrent write disturbed before it gives up.
const READ_ATTEMPTS: usize = 8;

impl ParamsSlot {
    /// A slot holding `initial` as version 0.
    pub fn new(initial: Params) -> Self {
        Self {
            seq: AtomicU64::new(0),
            words: initial.to_words().map(|v| AtomicU64::new(v.to_bits())),
            writer: Mutex::new(()),
        }
    }

    /// Publishes a whole set (validated by the caller) and returns its version. Not for the
    /// control thread: writers take a lock among themselves.
    pub fn publish(&self, p: Params) -> u64 {
        let _w = self.writer.lock().unwrap_or_else(|e| e.into_inner());
        let s = self.seq.load(Ordering::Relaxed);
        self.seq.store(s + 1, Ordering::Relaxed);
        fence(Ordering::Release);
        for (slot, v) in self.words.iter().zip(p.to_words()) {
            slot.store(v.to_bits(), Ordering::Relaxed);
        }
        self.seq.store(s + 2, Ordering::Release);
        (s + 2) / 2
    }

    /// The current version and set, or `None` if writes kept disturbing the copy. Wait-free in
    /// the absence of writers; bounded otherwise.
    pub fn try_load(&self) -> Option<(u64, Params)> {
        for _ in 0..READ_ATTEMPTS {
            let s1 = self.seq.load(Ordering::Acquire);
            if s1 & 1 == 1 {
                std::hint::spin_loop();
                continue;
            }
            let w: [f64; WORDS] = std::array::from_fn(|i| f64::from_bits(self.words[i].load(Ordering::Relaxed)));
            fence(Ordering::Acquire);
            if self.seq.load(Ordering::Relaxed) == s1 {
                return Some((s1 / 2, Params::from_words(w)));
            }
        }
        None
    }

    /// The current set, waiting out a write in progress (for the socket side, not the tick).
    pub fn load(&self) -> (u64, Params) {
        loop {
            if let Some(v) = self.try_load() {
                return v;
            }
            std::thread::yield_now();
        }
    }

    pub fn version(&self) -> u64 {
        self.seq.load(Ordering::Acquire) / 2
    }
}

/// The control thread's view of a [`ParamsSlot`]: call [`ParamsReader::poll`] at the start of every
/// tick and apply what it returns before anything else in that tick.
#[derive(Debug)]
pub struct ParamsReader {
    slot: std::sync::Arc<ParamsSlot>,
    version: u64,
}

impl ParamsReader {
    /// A reader that has seen the slot's current version.
    pub fn new(slot: std::sync::Arc<ParamsSlot>) -> Self {
        let version = slot.version();
        Self { slot, version }
    }

    /// `Some(set)` when a newer version was published since the last poll. No lock, no allocation.
    pub fn poll(&mut self) -> Option<Params> {
        if self.slot.version() == self.version {
            return None;
        }
        let (v, p) = self.slot.try_load()?;
        if v == self.version {
            return None;
        }
        self.version = v;
        Some(p)
    }

    /// The version last returned by [`ParamsReader::poll`].
    pub fn version(&self) -> u64 {
        self.version
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    use super::*;

    fn uniform(v: f64) -> Params {
        Params::from_words([v; WORDS])
    }

    #[test]
    fn set_validates_like_the_config() {
        let mut p = uniform(0.1);
        p.set("thresholds.f_c_th", 0.02).unwrap();
        p.set("alpha_p", 7.0).unwrap();
        assert_eq!((p.get("f_c_th"), p.get("alpha_p")), (Some(0.02), Some(7.0)));
        let e = p.set("f_z_th", -1.0).unwrap_err();
        assert!(e.starts_with("f_z_th: must be a finite number in [0, 50] N ("), "{e}");
        assert!(e.ends_with("got -1.0"), "{e}");
        assert!(p.set("alpha_c", f64::NAN).unwrap_err().starts_with("alpha_c: must be a finite number in [0, 200] N"));
        for (key, huge) in [("alpha_c", 1e300), ("alpha_p", 1e308), ("f_z_th", 51.0), ("q_e_th", 0.2)] {
            let e = p.set(key, huge).unwrap_err();
            assert!(e.starts_with(&format!("{key}: must be a finite number in [")), "{e}");
        }
        assert!(p.set("f_c_thh", 1.0).unwrap_err().contains("unknown parameter `f_c_thh`"));
        assert_eq!(p.get("f_z_th"), Some(0.1), "a refused value changes nothing");
        let bad = Params::from_words([0.1, -0.1, 0.1, 0.1, f64::INFINITY, 1.0, 1.0]);
        let e = bad.validate().unwrap_err();
        assert!(e.contains("f_p_th") && e.contains("q_e_th") && !e.contains("alpha"), "{e}");
        for (k, r) in PARAM_KEYS.iter().zip(PARAM_RANGES) {
            assert_eq!(r.key, format!("{}.{k}", Params::section(k).unwrap()), "the config file's range of {k}");
        }
        assert_eq!(Params::section("alpha_c"), Some("gains"));
        assert_eq!(Params::section("q_e_th"), Some("thresholds"));
    }

    #[test]
    fn reader_sees_each_new_version_once_at_its_next_poll() {
        let slot = Arc::new(ParamsSlot::new(uniform(1.0)));
        let mut r = ParamsReader::new(slot.clone());
        assert_eq!(r.poll(), None);
        assert_eq!(slot.publish(uniform(2.0)), 1);
        assert_eq!(r.poll(), Some(uniform(2.0)));
        assert_eq!(r.poll(), None);
        slot.publish(uniform(3.0));
        slot.publish(uniform(4.0));
        assert_eq!(r.poll(), Some(uniform(4.0)), "only the newest set matters");
        assert_eq!(r.version(), 3);
        assert_eq!(slot.load(), (3, uniform(4.0)));
    }

    /// Two writers publish sets whose seven values are all equal (the set's number); four readers
    /// check that every set they see is whole and that versions never go back.
    #[test]
    fn concurrent_publishes_never_tear() {
        let slot = Arc::new(ParamsSlot::new(uniform(0.0)));
        let stop = Arc::new(AtomicBool::new(false));
        let readers: Vec<_> = (0..4)
            .map(|_| {
                let (slot, stop) = (slot.clone(), stop.clone());
                std::thread::spawn(move || {
                    let mut r = ParamsReader::new(slot.clone());
                    let (mut seen, mut last) = (0u64, 0u64);
                    // Until stopped, and at least until one set was seen (a reader the scheduler
                    // starts only after the writers finished still checks the final set).
                    while !stop.load(Ordering::Relaxed) || seen == 0 {
                        if let Some((v, p)) = slot.try_load() {
                            let w = p.to_words();
                            assert!(w.iter().all(|&x| x == w[0]), "torn set {w:?}");
                            assert!(v >= last, "version went back");
                            last = v;
                            seen += 1;
                        }
                        if let Some(p) = r.poll() {
                            let w = p.to_words();
                            assert!(w.iter().all(|&x| x == w[0]), "torn set {w:?}");
                        }
                    }
                    seen
                })
            })
            .collect();
        let writers: Vec<_> = (0..2)
            .map(|k| {
                let slot = slot.clone();
                std::thread::spawn(move || {
                    for i in 0..20_000u32 {
                        slot.publish(uniform(f64::from(i * 2 + k)));
                    }
                })
            })
            .collect();
        for w in writers {
            w.join().unwrap();
        }
        stop.store(true, Ordering::Relaxed);
        for r in readers {
            assert!(r.join().unwrap() > 0);
        }
        assert_eq!(slot.version(), 40_000);
    }
}
