//! The training environment runs the same tick as `civs simulate`: a learner that decides with
//! the firmware's int8 network on the states the environment hands it reproduces the `drl`
//! protocol's run bit for bit, and the rewards it receives are those of its Transmits.

use civs_firmware::config::INPUT_LEN;
use civs_firmware::policy::{decide, Action};
use civs_firmware::qnet::{Arena, Plan};
use civs_firmware::window::StateWindow;
use civs_model::env::{Agent, Environment, Episode, Feedback, Observation};
use civs_sim::config::RunConfig;
use civs_sim::env::SimEnvironment;
use civs_sim::protocols::ProtocolKind;
use civs_sim::sim::RewardConfig;

/// Decides as the firmware's `Decision` would, from the environment's compact states.
struct FirmwareAgent<'a> {
    plan: Plan<'a>,
    arena: Box<Arena>,
    transmits: u64,
    discards: u64,
    rewarded_discards: u64,
    reward_sum: f64,
}

impl Agent for FirmwareAgent<'_> {
    fn act(&mut self, _tick: u32, observations: &[Observation], actions: &mut Vec<Action>) {
        actions.clear();
        let mut input = [0.0f32; INPUT_LEN];
        for o in observations {
            StateWindow::from_compact(&o.state)
                .expect("the environment hands the firmware's own encoding")
                .write_input(&mut input);
            actions.push(decide(&self.plan.forward_i8(&input, &mut self.arena)));
        }
    }

    fn feedback(&mut self, _tick: u32, feedback: &[Feedback]) {
        for f in feedback {
            match f.action {
                Action::Transmit => self.transmits += 1,
                Action::Discard => {
                    self.discards += 1;
                    self.rewarded_discards += u64::from(f.reward != 0.0);
                }
            }
            self.reward_sum += f64::from(f.reward);
        }
    }
}

#[test]
fn a_learner_deciding_with_the_firmware_reproduces_the_drl_protocol_bit_for_bit() {
    // Seed 5's random weights transmit on some states and discard on others.
    let blob = civs_model::random_blob(5, 50, false).expect("random blob");
    let episode = Episode {
        map: "town02".into(),
        vehicles: 30,
        seed: 11,
        duration_s: 4.0,
    };
    let mut env = SimEnvironment {
        base: RunConfig::default(),
        reward: RewardConfig::default(),
    };
    let mut agent = FirmwareAgent {
        plan: Plan::from_blob(&blob).expect("valid blob"),
        arena: Box::new(Arena::new()),
        transmits: 0,
        discards: 0,
        rewarded_discards: 0,
        reward_sum: 0.0,
    };
    let learned = env
        .run_episode(&episode, &mut agent, &mut |_, _| {})
        .expect("episode runs");

    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("random.blob");
    std::fs::write(&path, &blob).expect("write blob");
    let mut config = env.config_of(&episode);
    config.protocol = ProtocolKind::Drl;
    config.model = Some(path);
    let drl = civs_sim::sim::run(&config, &mut |_, _| {})
        .expect("drl run")
        .report
        .metrics;

    assert_eq!(learned.ticks, 40);
    assert_eq!(learned.detection_ratio, drl.detection_ratio);
    assert_eq!(learned.detection_ratio_tracked, drl.detection_ratio_tracked);
    assert_eq!(learned.packet_reception_ratio, drl.packet_reception_ratio);
    assert_eq!(
        learned.objects_per_vehicle_per_s,
        drl.objects_per_vehicle_per_s
    );
    assert_eq!(learned.transmit_share, drl.transmit_share);
    // Every vehicle-tick was a decision: 30 vehicles × 40 ticks, both actions taken.
    assert_eq!(agent.transmits + agent.discards, 30 * 40);
    assert!(
        agent.transmits > 0 && agent.discards > 0,
        "{} / {}",
        agent.transmits,
        agent.discards
    );
    let share = agent.transmits as f64 / 1200.0;
    assert!(
        (Some((share * 1e6).round() / 1e6) == drl.transmit_share),
        "{share} vs {:?}",
        drl.transmit_share
    );
    // A Discard earns 0; Transmits to 29 neighbours earn something.
    assert_eq!(agent.rewarded_discards, 0);
    assert!(agent.reward_sum != 0.0);
}
