//! The campaign as a list of runs: its sizes, each run's identity, the groups a run depends
//! within, and the shards.
//!
//! A *group* is what must run on one machine, in order: at one density and seed, `drl` first and
//! `random` after it, because `random` transmits at the Transmit share `drl` measured there (the
//! reference issue 8 asks for). A checkpoint run is a group of its own. Shards are slices of
//! groups, so every shard is self-contained and a merge needs nothing but their outputs.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::protocols::ProtocolKind;

use super::artifacts::{Artifacts, CheckpointInfo};

/// The test map: the paper's Map 2, never trained on.
pub const MAP: &str = "town02";

/// Seeds the training used (town01 episodes 1–9, the validation runs 1001, `civs verify`
/// 2001): a campaign refuses them.
pub const TRAINING_SEEDS: [u64; 11] = [1, 2, 3, 4, 5, 6, 7, 8, 9, 1001, 2001];

/// The protocols run at every density and seed, in the order they run (`drl` before `random`).
pub const PROTOCOLS: [ProtocolKind; 6] = [
    ProtocolKind::Drl,
    ProtocolKind::Periodic,
    ProtocolKind::Etsi,
    ProtocolKind::EtsiLookahead,
    ProtocolKind::Novelty,
    ProtocolKind::Random,
];

/// How big the campaign is (`--sizes FILE`, TOML with these keys; `--quick` and the default are
/// two presets).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sizes {
    /// Connected vehicles of the main runs.
    pub densities: Vec<usize>,
    /// Seeds of the main runs.
    pub seeds: Vec<u64>,
    /// Simulated seconds of a main run.
    pub duration_s: f64,
    /// Densities of the checkpoint runs (Figures 8 and 9); each must be one of `densities`,
    /// whose `periodic` and `etsi` runs are the figures' references.
    pub checkpoint_densities: Vec<usize>,
    /// Seeds of the checkpoint runs (each one of `seeds`).
    pub checkpoint_seeds: Vec<u64>,
    /// Simulated seconds of a checkpoint run.
    pub checkpoint_duration_s: f64,
    /// Run at most this many checkpoints, spread evenly over the training from the first to the
    /// last (all when absent): a training may write many.
    #[serde(default)]
    pub max_checkpoints: Option<usize>,
}

impl Sizes {
    /// The full campaign: 4 densities × 5 seeds × 60 s for the six protocols; up to 8
    /// checkpoints at every density with 2 seeds × 30 s (the time budget: docs/reproduce.md).
    pub fn full() -> Sizes {
        Sizes {
            densities: vec![50, 100, 150, 200],
            seeds: vec![101, 102, 103, 104, 105],
            duration_s: 60.0,
            checkpoint_densities: vec![50, 100, 150, 200],
            checkpoint_seeds: vec![101, 102],
            checkpoint_duration_s: 30.0,
            max_checkpoints: Some(8),
        }
    }

    /// `--quick`: 2 densities × 2 seeds × 10 s; up to 6 checkpoints at 200 vehicles, 1 seed ×
    /// 10 s.
    pub fn quick() -> Sizes {
        Sizes {
            densities: vec![50, 200],
            seeds: vec![101, 102],
            duration_s: 10.0,
            checkpoint_densities: vec![200],
            checkpoint_seeds: vec![101],
            checkpoint_duration_s: 10.0,
            max_checkpoints: Some(6),
        }
    }

    /// Read a `--sizes` file.
    pub fn from_file(path: &Path) -> anyhow::Result<Sizes> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("cannot read --sizes {}: {e}", path.display()))?;
        let sizes: Sizes = toml::from_str(&text).map_err(|e| {
            anyhow::anyhow!(
                "--sizes {}: {e}(keys: densities, seeds, duration_s, checkpoint_densities, \
                 checkpoint_seeds, checkpoint_duration_s, optional max_checkpoints)",
                path.display()
            )
        })?;
        sizes.validate()?;
        Ok(sizes)
    }

    /// Refuse what would not be the paper's evaluation or could not run.
    pub fn validate(&self) -> anyhow::Result<()> {
        let bad = |what: String| Err(anyhow::anyhow!("campaign sizes: {what}"));
        if self.densities.is_empty() || self.seeds.is_empty() {
            return bad("densities and seeds must not be empty".into());
        }
        for &n in self.densities.iter().chain(&self.checkpoint_densities) {
            if !(1..=1000).contains(&n) {
                return bad(format!("{n} vehicles: allowed 1–1000"));
            }
        }
        for seed in self.seeds.iter().chain(&self.checkpoint_seeds) {
            if TRAINING_SEEDS.contains(seed) {
                return bad(format!(
                    "seed {seed} was used in training (seeds 1–9, 1001, 2001); use others, e.g. 101–105"
                ));
            }
        }
        for d in [self.duration_s, self.checkpoint_duration_s] {
            if !(d.is_finite() && d >= 0.1) {
                return bad(format!("duration {d} s: at least one 0.1 s tick"));
            }
        }
        if self.max_checkpoints == Some(0) {
            return bad("max_checkpoints = 0: Figures 8 and 9 need at least one".into());
        }
        if let Some(n) = self
            .checkpoint_densities
            .iter()
            .find(|n| !self.densities.contains(n))
        {
            return bad(format!(
                "checkpoint density {n} is not one of densities {:?} (its periodic and etsi runs are the references)",
                self.densities
            ));
        }
        if let Some(s) = self
            .checkpoint_seeds
            .iter()
            .find(|s| !self.seeds.contains(s))
        {
            return bad(format!(
                "checkpoint seed {s} is not one of seeds {:?}",
                self.seeds
            ));
        }
        for list in [&self.densities, &self.checkpoint_densities] {
            let mut sorted = list.clone();
            sorted.sort_unstable();
            sorted.dedup();
            if sorted.len() != list.len() {
                return bad(format!("{list:?}: a density twice"));
            }
        }
        for list in [&self.seeds, &self.checkpoint_seeds] {
            let mut sorted = list.clone();
            sorted.sort_unstable();
            sorted.dedup();
            if sorted.len() != list.len() {
                return bad(format!("{list:?}: a seed twice"));
            }
        }
        Ok(())
    }
}

/// What a campaign is, as `campaign.json` records it: the same in every shard of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Campaign {
    /// The map.
    pub map: String,
    /// Its sizes.
    pub sizes: Sizes,
    /// FNV-1a 64 of the shipped blob the `drl` runs use.
    pub model_fnv: String,
    /// The checkpoints run for Figures 8 and 9.
    pub checkpoints: Vec<CheckpointInfo>,
}

/// One run's identity: what `run.json` in its folder holds (with `transmit_share` for `random`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunSpec {
    /// `<protocol>-<vehicles>-seed<seed>[-ckptNNN]`, its folder's name.
    pub id: String,
    /// The protocol.
    pub protocol: ProtocolKind,
    /// Connected vehicles.
    pub vehicles: usize,
    /// Seed.
    pub seed: u64,
    /// Simulated seconds.
    pub duration_s: f64,
    /// The checkpoint whose blob `drl` runs (none: the shipped blob).
    pub checkpoint: Option<u32>,
    /// FNV-1a 64 of the blob (`drl` only).
    pub model_fnv: Option<String>,
}

impl RunSpec {
    /// The `drl` run whose Transmit share this `random` run takes.
    pub fn share_source(&self) -> Option<String> {
        (self.protocol == ProtocolKind::Random)
            .then(|| run_id(ProtocolKind::Drl, self.vehicles, self.seed, None))
    }
}

/// A run's folder name.
pub fn run_id(
    protocol: ProtocolKind,
    vehicles: usize,
    seed: u64,
    checkpoint: Option<u32>,
) -> String {
    match checkpoint {
        Some(c) => format!("{}-{vehicles}-seed{seed}-ckpt{c:03}", protocol.name()),
        None => format!("{}-{vehicles}-seed{seed}", protocol.name()),
    }
}

/// Runs that execute in order on one machine.
#[derive(Clone, Debug, PartialEq)]
pub struct Group {
    /// The runs, in order.
    pub runs: Vec<RunSpec>,
}

impl Campaign {
    /// The campaign of `sizes` with the model of `artifacts`.
    pub fn new(sizes: Sizes, artifacts: &Artifacts) -> Campaign {
        Campaign {
            map: MAP.into(),
            sizes,
            model_fnv: artifacts.model.fnv.clone(),
            checkpoints: artifacts
                .checkpoints
                .iter()
                .map(|(c, _)| c.clone())
                .collect(),
        }
    }

    /// Every group, in a fixed order: main groups by density then seed, then checkpoint runs
    /// by checkpoint, density, seed.
    pub fn groups(&self) -> Vec<Group> {
        let s = &self.sizes;
        let mut groups = Vec::new();
        for &vehicles in &s.densities {
            for &seed in &s.seeds {
                let runs = PROTOCOLS
                    .iter()
                    .map(|&protocol| RunSpec {
                        id: run_id(protocol, vehicles, seed, None),
                        protocol,
                        vehicles,
                        seed,
                        duration_s: s.duration_s,
                        checkpoint: None,
                        model_fnv: (protocol == ProtocolKind::Drl).then(|| self.model_fnv.clone()),
                    })
                    .collect();
                groups.push(Group { runs });
            }
        }
        for c in &self.checkpoints {
            for &vehicles in &s.checkpoint_densities {
                for &seed in &s.checkpoint_seeds {
                    groups.push(Group {
                        runs: vec![RunSpec {
                            id: run_id(ProtocolKind::Drl, vehicles, seed, Some(c.checkpoint)),
                            protocol: ProtocolKind::Drl,
                            vehicles,
                            seed,
                            duration_s: s.checkpoint_duration_s,
                            checkpoint: Some(c.checkpoint),
                            model_fnv: Some(c.blob_fnv.clone()),
                        }],
                    });
                }
            }
        }
        groups
    }

    /// Every run, in group order.
    pub fn runs(&self) -> Vec<RunSpec> {
        self.groups().into_iter().flat_map(|g| g.runs).collect()
    }

    /// The groups of shard `index` (1-based) of `count`: every `count`-th group from the
    /// `index`-th, so each shard has its share of every density.
    pub fn shard(&self, shard: Shard) -> Vec<Group> {
        self.groups()
            .into_iter()
            .enumerate()
            .filter(|(i, _)| i % shard.count == shard.index - 1)
            .map(|(_, g)| g)
            .collect()
    }
}

/// At most `max` of `all`, spread evenly: the first, the last, and between them those nearest to
/// equal steps.
pub fn spread<T: Clone>(all: &[T], max: Option<usize>) -> Vec<T> {
    let k = all.len();
    match max {
        Some(m) if m < k => {
            if m == 1 {
                return all.last().cloned().into_iter().collect();
            }
            (0..m)
                .filter_map(|i| all.get((i * (k - 1) + (m - 1) / 2) / (m - 1)).cloned())
                .collect()
        }
        _ => all.to_vec(),
    }
}

/// `--shard I/N`: the I-th (1-based) of N slices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// 1 … count.
    pub index: usize,
    /// Slices.
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("{s:?}: expected I/N, e.g. 1/4 (the first of 4 shards)"))?;
        let parse = |v: &str| v.trim().parse::<usize>().ok();
        match (parse(i), parse(n)) {
            (Some(index), Some(count)) if count >= 1 && (1..=count).contains(&index) => {
                Ok(Shard { index, count })
            }
            (Some(index), Some(count)) => Err(format!(
                "shard {index}/{count} is out of range: I runs from 1 to N (N ≥ 1); with a \
                 Slurm array use --array=1-{count} and --shard $SLURM_ARRAY_TASK_ID/{count}"
            )),
            _ => Err(format!("{s:?}: expected two whole numbers I/N, e.g. 1/4")),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn campaign(checkpoints: u32) -> Campaign {
        Campaign {
            map: MAP.into(),
            sizes: Sizes {
                densities: vec![50, 200],
                seeds: vec![101, 102],
                duration_s: 1.0,
                checkpoint_densities: vec![200],
                checkpoint_seeds: vec![101],
                checkpoint_duration_s: 0.5,
                max_checkpoints: None,
            },
            model_fnv: "m".into(),
            checkpoints: (0..checkpoints)
                .map(|c| CheckpointInfo {
                    checkpoint: c,
                    episodes: u64::from(c) * 4,
                    train_seconds: f64::from(c) * 100.0,
                    blob_fnv: format!("c{c}"),
                })
                .collect(),
        }
    }

    #[test]
    fn two_densities_two_seeds_three_checkpoints_make_four_groups_of_six_and_three_of_one() {
        let groups = campaign(3).groups();
        assert_eq!(groups.len(), 4 + 3);
        assert!(groups[..4].iter().all(|g| g.runs.len() == 6));
        assert!(groups[4..].iter().all(|g| g.runs.len() == 1));
        assert_eq!(groups[0].runs[0].id, "drl-50-seed101");
        assert_eq!(groups[0].runs[5].id, "random-50-seed101");
        assert_eq!(groups[3].runs[2].id, "etsi-200-seed102");
        assert_eq!(groups[6].runs[0].id, "drl-200-seed101-ckpt002");
        assert_eq!(groups[6].runs[0].model_fnv.as_deref(), Some("c2"));
        assert_eq!(groups[6].runs[0].duration_s, 0.5);
    }

    #[test]
    fn random_takes_the_share_of_drl_at_its_density_and_seed_in_its_own_group() {
        let groups = campaign(0).groups();
        for g in &groups {
            let random = &g.runs[5];
            let source = random.share_source().unwrap();
            let drl_position = g.runs.iter().position(|r| r.id == source).unwrap();
            assert_eq!(drl_position, 0);
        }
    }

    #[test]
    fn two_shards_hold_every_group_once() {
        let c = campaign(3);
        let one = c.shard(Shard { index: 1, count: 2 });
        let two = c.shard(Shard { index: 2, count: 2 });
        assert_eq!(one.len(), 4);
        assert_eq!(two.len(), 3);
        let mut ids: Vec<String> = one
            .iter()
            .chain(&two)
            .flat_map(|g| g.runs.iter().map(|r| r.id.clone()))
            .collect();
        ids.sort();
        let mut all: Vec<String> = c.runs().into_iter().map(|r| r.id).collect();
        all.sort();
        assert_eq!(ids, all);
    }

    #[test]
    fn at_most_four_of_ten_checkpoints_are_the_first_the_last_and_two_evenly_between() {
        let all: Vec<u32> = (0..10).collect();
        // Steps of 9 / 3 = 3: indices 0, 3, 6, 9.
        assert_eq!(spread(&all, Some(4)), [0, 3, 6, 9]);
        // Steps of 9 / 4 = 2.25: 0, 2.25, 4.5, 6.75, 9, rounded to nearest.
        assert_eq!(spread(&all, Some(5)), [0, 2, 5, 7, 9]);
        assert_eq!(spread(&all, Some(1)), [9]);
        assert_eq!(spread(&all, Some(20)), all);
        assert_eq!(spread(&all, None), all);
    }

    #[test]
    fn a_shard_out_of_range_is_refused_with_what_to_pass() {
        assert_eq!("2/3".parse::<Shard>(), Ok(Shard { index: 2, count: 3 }));
        let e = "0/3".parse::<Shard>().unwrap_err();
        assert!(e.contains("out of range: I runs from 1 to N"), "{e}");
        assert!("4/3".parse::<Shard>().is_err());
        assert!("1/0".parse::<Shard>().is_err());
        assert!("half".parse::<Shard>().is_err());
    }

    #[test]
    fn training_seeds_and_checkpoint_densities_outside_the_grid_are_refused() {
        let mut s = Sizes::full();
        s.seeds = vec![101, 1001];
        let e = s.validate().unwrap_err().to_string();
        assert!(e.contains("seed 1001 was used in training"), "{e}");
        let mut s = Sizes::full();
        s.checkpoint_densities = vec![75];
        assert!(s.validate().is_err());
        assert!(Sizes::full().validate().is_ok());
        assert!(Sizes::quick().validate().is_ok());
    }
}
