//! Link faults: loss, duplication, reordering and corruption at the configured rates, seeded.

use crate::skinsim_common;

use skin_protocol::{SeqStep, sequence_step};
use skind::skin::SkinMode;
use skind_tools::skinsim::{LinkFaults, Outbox, Scenario, SimOptions, SkinSim};
use skinsim_common::*;

fn frames(faults: LinkFaults, seed: u64) -> Vec<Vec<u8>> {
    let config = minimal();
    let opts = SimOptions { seed, mode: Some(SkinMode::Data), link_faults: faults, ..Default::default() };
    let mut sim = SkinSim::new(&config, Scenario::idle(), opts).unwrap();
    let mut out = Outbox::new();
    let mut all = Vec::new();
    // 2000 steps of 4 ms: one DATA frame (4 cells) per step plus 80 STATUS records.
    for k in 0..2000u64 {
        out.clear();
        sim.step_scripted(k * 4_000_000, &mut out);
        all.extend(out.iter().map(|(_, f)| f.to_vec()));
    }
    all
}

#[test]
fn no_faults_by_default() {
    let f = frames(LinkFaults::default(), 1);
    assert_eq!(f.len(), 2000);
    let seqs: Vec<u32> = f.iter().map(|x| skin_protocol::decode(x).unwrap().0.sequence).collect();
    assert_eq!(seqs, (0..2000).collect::<Vec<u32>>());
}

fn seqs(f: &[Vec<u8>]) -> Vec<u32> {
    f.iter().map(|x| skin_protocol::decode(x).unwrap().0.sequence).collect()
}

#[test]
fn loss_duplication_reordering_corruption_at_their_rates() {
    let clean = frames(LinkFaults::default(), 3);
    let at = |f: LinkFaults| frames(f, 3);
    // 2000 frames at 5 %: about 100 affected each (binomial, sigma about 10).
    let lost = at(LinkFaults { loss: 0.05, ..Default::default() });
    assert!((60..=140).contains(&(2000 - lost.len())), "lost {}", 2000 - lost.len());
    let s = seqs(&lost);
    let gaps: u32 = s.windows(2).map(|w| w[1] - w[0] - 1).sum();
    assert_eq!(gaps as usize, 2000 - lost.len(), "every loss is a sequence gap");

    let dup = at(LinkFaults { duplication: 0.05, ..Default::default() });
    assert!((60..=140).contains(&(dup.len() - 2000)), "duplicated {}", dup.len() - 2000);
    let s = seqs(&dup);
    assert_eq!(s.windows(2).filter(|w| matches!(sequence_step(w[0], w[1]), SeqStep::Stale)).count(), dup.len() - 2000);

    let reo = at(LinkFaults { reordering: 0.05, ..Default::default() });
    let s = seqs(&reo);
    let mut sorted = s.clone();
    sorted.sort();
    assert_eq!(sorted, (0..2000).collect::<Vec<u32>>(), "nothing lost, nothing added");
    let late = s.windows(2).filter(|w| w[1] < w[0]).count();
    assert!((60..=140).contains(&late), "reordered {late}");

    let bad = at(LinkFaults { corruption: 0.05, ..Default::default() });
    assert_eq!(bad.len(), 2000);
    let differ = bad.iter().zip(&clean).filter(|(a, b)| a != b).count();
    assert!((60..=140).contains(&differ), "corrupted {differ}");
    assert!(bad.iter().zip(&clean).all(|(a, b)| a.len() == b.len()), "one bit flipped, length kept");

    let all = LinkFaults { loss: 0.05, duplication: 0.05, reordering: 0.05, corruption: 0.05 };
    assert_eq!(at(all), at(all), "deterministic for one seed");
    assert_ne!(at(all), frames(all, 4), "another seed, other faults");
}
