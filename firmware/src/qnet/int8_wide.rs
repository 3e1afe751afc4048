//! The int8 forward pass for hosts (x86-64 and every other target with 64-bit atomics, which a
//! Cortex-M4F lacks): [`super::Int8Kernel::Wide`], the scatter kernels of [`super::packed`] on
//! weights prepared into the [`super::Arena`].
//!
//! The arena keeps one [`Prepared`] copy of a plan's weights (306 kB) and the identity of the
//! plan it was prepared from: every [`Plan::from_blob`] takes a new number from a process-wide
//! 64-bit counter, copies of a plan keep it, and a plan borrows its blob immutably, so the same
//! number means the very same bytes. A pass with another plan prepares the arena again (about
//! a millisecond); the prepared weights can never be stale.
//!
//! Where 64-bit atomics are missing (32-bit Arm), the scratch is one byte and `Wide` runs the
//! reference kernels.

#[cfg(target_has_atomic = "64")]
mod host {
    use core::sync::atomic::{AtomicU64, Ordering};

    use super::super::packed::Prepared;
    use super::super::{Plan, QValuesI8};
    use crate::config::INPUT_LEN;

    /// The number of the next plan validated in this process (0 is no plan).
    static NEXT_PLAN: AtomicU64 = AtomicU64::new(1);

    /// A new plan number, never 0 and never repeated (2^64 validations are out of reach).
    pub(crate) fn next_plan_id() -> u64 {
        NEXT_PLAN.fetch_add(1, Ordering::Relaxed)
    }

    /// The prepared weights of the plan numbered `plan`, or of none (`plan == 0`).
    pub(crate) struct WideScratch {
        prepared: Prepared,
        plan: u64,
    }

    impl WideScratch {
        pub(crate) const fn new() -> Self {
            WideScratch {
                prepared: Prepared::new(),
                plan: 0,
            }
        }

        /// The int8 pass of `plan` on its prepared weights, preparing them first unless they
        /// are this very plan's (plan numbers start at 1: 0 is none).
        pub(crate) fn forward_i8(
            &mut self,
            plan: &Plan<'_>,
            input: &[f32; INPUT_LEN],
        ) -> Option<QValuesI8> {
            if self.plan != plan.id {
                self.prepared.fill(plan);
                self.plan = plan.id;
            }
            Some(self.prepared.forward_i8(plan, input))
        }
    }
}

#[cfg(not(target_has_atomic = "64"))]
mod host {
    use super::super::{Plan, QValuesI8};
    use crate::config::INPUT_LEN;

    /// Nothing prepared: the reference kernels run instead.
    pub(crate) struct WideScratch {
        _none: bool,
    }

    impl WideScratch {
        pub(crate) const fn new() -> Self {
            WideScratch { _none: false }
        }

        pub(crate) fn forward_i8(
            &mut self,
            _plan: &Plan<'_>,
            _input: &[f32; INPUT_LEN],
        ) -> Option<QValuesI8> {
            None
        }
    }
}

#[cfg(target_has_atomic = "64")]
pub(crate) use host::next_plan_id;
pub(crate) use host::WideScratch;
