//! The per-tick CPM decision (paper §III): project, estimate ψ, push the state window, run the
//! Q-network, and Transmit or Discard the CPM.
//!
//! [`Decision::tick`] is exactly the composition of the public stages
//! [`Decision::project`] → [`Decision::estimate_load`] → [`Decision::push_window`] →
//! [`Decision::forward_i8`] (→ [`Decision::forward_f32`]) → [`decide`] → [`cpm_of`], so
//! the Cortex-M image can time each stage by calling them one by one.
//!
//! - **Action**: the argmax of the int8 path's raw int32 Q-values `[Q(Transmit), Q(Discard)]`;
//!   a tie is a Discard (sending costs channel capacity, so the cheaper action wins ties).
//! - **CPM** (when Transmitting): the ego's station data (id, tick, pose, speed) and its locally
//!   perceived objects with finite positions, nearest first, at most
//!   [`MAX_OBJECTS`](crate::config::MAX_OBJECTS) (the nearest ones when more are perceived;
//!   equal ranges keep their input order). The paper sends only local perception. The sensor
//!   information container is included on ticks that are multiples of
//!   [`SENSOR_INFO_PERIOD_TICKS`] (once a second). A Transmit with no object to report sends
//!   nothing ([`cpm_of`]): such a CPM tells a receiver nothing, and the paper's baseline likewise
//!   sends only when it perceives something.
//! - **Tick numbers**: see [`crate::window`] — gaps become missing rows, a tick that does not
//!   follow the last one clears the window. The outcome reports which happened.

use crate::config::{ObuConfig, CELLS, INPUT_LEN, SENSOR_INFO_PERIOD_TICKS};
use crate::congestion::{self, NetworkLoad};
pub use crate::messages::Action;
use crate::messages::{Bsm, Cpm, Cpms, ObjectList, PerceivedObject};
use crate::projection::{self, Category};
use crate::qnet::{Arena, BlobError, PackedPlan, Plan, QValuesI8};
use crate::window::{Continuity, Row, StateWindow};

/// What the OBU is handed each 100 ms tick.
#[derive(Clone, Copy, Debug)]
pub struct TickInputs<'i> {
    /// Tick number (100 ms each).
    pub tick: u32,
    /// The ego vehicle's own state, as in its BSM.
    pub ego: Bsm,
    /// Local detections, in the ego's vehicle frame.
    pub detections: &'i [PerceivedObject],
    /// BSMs received this tick.
    pub bsms: &'i [Bsm],
    /// CPMs received this tick (`Cpms::Slice(&list)`, or references: [`Cpms::Refs`]).
    pub cpms: Cpms<'i>,
}

/// What the OBU decided in one tick, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct TickOutcome {
    /// The tick decided.
    pub tick: u32,
    /// Transmit or Discard.
    pub action: Action,
    /// The int8 path's Q-values (the decision is taken on `q.raw`).
    pub q: QValuesI8,
    /// The f32 path's Q-values, when the float check is on and the blob has float weights.
    pub q_f32: Option<[f32; 2]>,
    /// This tick's circular projection.
    pub cells: [Category; CELLS],
    /// This tick's network load.
    pub psi: NetworkLoad,
    /// How the tick number continued the window.
    pub continuity: Continuity,
    /// The CPM to broadcast, when Transmitting.
    pub cpm: Option<Cpm>,
}

/// Stages 1–3 of every decision maker: the projection, ψ and the state window.
struct Stages {
    config: ObuConfig,
    window: StateWindow,
}

impl Stages {
    fn new(config: ObuConfig) -> Self {
        Stages {
            config,
            window: StateWindow::new(),
        }
    }

    fn project(&self, inputs: &TickInputs<'_>) -> [Category; CELLS] {
        let i = inputs;
        projection::project(&self.config, &i.ego, i.detections, i.bsms, i.cpms)
    }

    fn estimate_load(&self, inputs: &TickInputs<'_>) -> NetworkLoad {
        congestion::estimate(&self.config, inputs.ego.station, inputs.bsms, inputs.cpms)
    }

    /// Stages 1–3 of a tick: the row pushed into the window, and what went into it.
    fn observe(&mut self, inputs: &TickInputs<'_>) -> Observed {
        let cells = self.project(inputs);
        let psi = self.estimate_load(inputs);
        let continuity = self.window.push(inputs.tick, Row { cells, psi });
        Observed {
            cells,
            psi,
            continuity,
        }
    }
}

/// Stages 1–3's results.
struct Observed {
    cells: [Category; CELLS],
    psi: NetworkLoad,
    continuity: Continuity,
}

impl Observed {
    /// The tick's outcome for the Q-values `q`: [`decide`], then [`cpm_of`].
    fn outcome(
        self,
        inputs: &TickInputs<'_>,
        q: QValuesI8,
        q_f32: Option<[f32; 2]>,
    ) -> TickOutcome {
        let action = decide(&q);
        TickOutcome {
            tick: inputs.tick,
            action,
            q,
            q_f32,
            cells: self.cells,
            psi: self.psi,
            continuity: self.continuity,
            cpm: cpm_of(action, inputs),
        }
    }
}

/// The OBU's decision maker: configuration, state window, Q-network plan and its scratch arena.
pub struct Decision<'a> {
    stages: Stages,
    plan: Plan<'a>,
    arena: Arena,
    input: [f32; INPUT_LEN],
    float_check: bool,
}

impl<'a> Decision<'a> {
    /// A decision maker with an empty window; the f32 check is off.
    pub fn new(config: ObuConfig, plan: Plan<'a>) -> Self {
        Decision {
            stages: Stages::new(config),
            plan,
            arena: Arena::new(),
            input: [0.0; INPUT_LEN],
            float_check: false,
        }
    }

    /// Validate `blob` and build a decision maker on it.
    pub fn from_blob(config: ObuConfig, blob: &'a [u8]) -> Result<Self, BlobError> {
        Ok(Self::new(config, Plan::from_blob(blob)?))
    }

    /// Also run the f32 path each tick (when the blob has float weights), to compare.
    pub fn set_float_check(&mut self, on: bool) {
        self.float_check = on;
    }

    /// The configuration.
    pub fn config(&self) -> &ObuConfig {
        &self.stages.config
    }

    /// The state window.
    pub fn window(&self) -> &StateWindow {
        &self.stages.window
    }

    /// The input tensor written by the last [`Decision::push_window`].
    pub fn input(&self) -> &[f32; INPUT_LEN] {
        &self.input
    }

    /// Forget the history (a new scenario).
    pub fn reset(&mut self) {
        self.stages.window.clear();
        self.input.fill(0.0);
    }

    /// Stage 1: the circular projection of this tick.
    pub fn project(&self, inputs: &TickInputs<'_>) -> [Category; CELLS] {
        self.stages.project(inputs)
    }

    /// Stage 2: the network load ψ of this tick.
    pub fn estimate_load(&self, inputs: &TickInputs<'_>) -> NetworkLoad {
        self.stages.estimate_load(inputs)
    }

    /// Stage 3: push the tick's row into the window and rewrite the input tensor.
    pub fn push_window(
        &mut self,
        tick: u32,
        cells: [Category; CELLS],
        psi: NetworkLoad,
    ) -> Continuity {
        let continuity = self.stages.window.push(tick, Row { cells, psi });
        self.stages.window.write_input(&mut self.input);
        continuity
    }

    /// Stage 4: the int8 forward pass on the current input tensor.
    pub fn forward_i8(&mut self) -> QValuesI8 {
        self.plan.forward_i8(&self.input, &mut self.arena)
    }

    /// Stage 4 on a host: the same int8 forward pass (the same bits) on weights prepared once,
    /// when `packed` was prepared from this decision's plan; otherwise [`Decision::forward_i8`].
    pub fn forward_i8_packed(&mut self, packed: &PackedPlan<'_>) -> QValuesI8 {
        if packed.plan().same_weights(&self.plan) {
            packed.forward_window(&self.stages.window)
        } else {
            self.forward_i8()
        }
    }

    /// Stage 4b: the f32 forward pass, when the float check is on and the blob has float weights.
    pub fn forward_f32(&mut self) -> Option<[f32; 2]> {
        if !self.float_check || !self.plan.has_float() {
            return None;
        }
        self.plan.forward_f32(&self.input, &mut self.arena).ok()
    }

    /// One 100 ms tick: all stages in order.
    pub fn tick(&mut self, inputs: &TickInputs<'_>) -> TickOutcome {
        self.tick_on(inputs, None)
    }

    /// [`Decision::tick`] with stage 4 on weights prepared once ([`Decision::forward_i8_packed`]):
    /// a host's decisions share one [`PackedPlan`]. The outcome is the same.
    pub fn tick_packed(&mut self, inputs: &TickInputs<'_>, packed: &PackedPlan<'_>) -> TickOutcome {
        self.tick_on(inputs, Some(packed))
    }

    fn tick_on(&mut self, inputs: &TickInputs<'_>, packed: Option<&PackedPlan<'_>>) -> TickOutcome {
        let observed = self.stages.observe(inputs);
        self.stages.window.write_input(&mut self.input);
        let q = match packed {
            Some(packed) => self.forward_i8_packed(packed),
            None => self.forward_i8(),
        };
        let q_f32 = self.forward_f32();
        observed.outcome(inputs, q, q_f32)
    }
}

/// A decision maker for a host that runs many of them on one shared [`PackedPlan`] (the
/// simulator's drl vehicles): the configuration and the state window only — no plan, arena or
/// input tensor (a [`Decision`] holds a 400 kB host arena). Its outcome is the one a
/// [`Decision`] on the packed plan's weights gives, tick for tick; there is no f32 check.
pub struct SharedDecision {
    stages: Stages,
}

impl SharedDecision {
    /// A decision maker with an empty window.
    pub fn new(config: ObuConfig) -> Self {
        SharedDecision {
            stages: Stages::new(config),
        }
    }

    /// The state window.
    pub fn window(&self) -> &StateWindow {
        &self.stages.window
    }

    /// One 100 ms tick on `packed`'s weights: [`Decision::tick_packed`]'s outcome.
    pub fn tick(&mut self, inputs: &TickInputs<'_>, packed: &PackedPlan<'_>) -> TickOutcome {
        let observed = self.stages.observe(inputs);
        let q = packed.forward_window(&self.stages.window);
        observed.outcome(inputs, q, None)
    }
}

/// The action of the int8 Q-values: Transmit only when `Q(Transmit) > Q(Discard)` in raw int32.
pub fn decide(q: &QValuesI8) -> Action {
    let [transmit, discard] = q.raw;
    if transmit > discard {
        Action::Transmit
    } else {
        Action::Discard
    }
}

/// The CPM broadcast for `action`: none for a Discard, and none for a Transmit when the ego has
/// no object to report (see the module docs); otherwise [`assemble_cpm`].
pub fn cpm_of(action: Action, inputs: &TickInputs<'_>) -> Option<Cpm> {
    if action != Action::Transmit {
        return None;
    }
    let cpm = assemble_cpm(inputs);
    (!cpm.objects.is_empty()).then_some(cpm)
}

/// The CPM the ego broadcasts this tick when it Transmits (see the module docs).
pub fn assemble_cpm(inputs: &TickInputs<'_>) -> Cpm {
    let ego = &inputs.ego;
    Cpm {
        station: ego.station,
        tick: inputs.tick,
        pose: ego.pose,
        speed: ego.speed,
        sensor_info: inputs.tick.is_multiple_of(SENSOR_INFO_PERIOD_TICKS),
        objects: nearest_objects(inputs.detections),
    }
}

/// The detections with finite positions, nearest first (ties in input order), at most the list's
/// capacity: when there are more, the nearest ones.
pub fn nearest_objects(detections: &[PerceivedObject]) -> ObjectList {
    let range_sq = |o: &PerceivedObject| o.ahead * o.ahead + o.left * o.left;
    let mut list = ObjectList::new();
    for o in detections
        .iter()
        .filter(|o| o.ahead.is_finite() && o.left.is_finite())
    {
        let r = range_sq(o);
        // First position whose object is strictly farther: equal ranges keep input order.
        let at = list
            .iter()
            .position(|p| range_sq(p) > r)
            .unwrap_or(list.len());
        if list.is_full() {
            if at == list.len() {
                continue;
            }
            list.pop();
        }
        // Cannot fail: there is room (not full, or one popped) and `at <= len`.
        let _ = list.insert(at, *o);
    }
    list
}
