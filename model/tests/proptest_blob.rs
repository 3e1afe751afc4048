//! Arbitrary bytes, and arbitrary mutations of a valid blob, into `Plan::from_blob` never panic;
//! whatever loads also runs both forward passes without panicking, and every int8 kernel gives
//! the reference kernel's bits on it.

use std::sync::OnceLock;

use civs_firmware::qnet::format::{self, HEADER_LEN};
use civs_firmware::qnet::{Arena, Int8Kernel, PackedPlan, Plan};
use civs_model::blob::seal_crc;
use civs_model::state::random_state;
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn blob(with_float: bool) -> &'static [u8] {
    static INT8: OnceLock<Vec<u8>> = OnceLock::new();
    static FLOAT: OnceLock<Vec<u8>> = OnceLock::new();
    let cell = if with_float { &FLOAT } else { &INT8 };
    cell.get_or_init(|| civs_model::random_blob(5, 16, with_float).unwrap())
}

/// The bytes of quantisation parameters: activation records and every per-channel array.
fn parameter_bytes() -> &'static [usize] {
    static BYTES: OnceLock<Vec<usize>> = OnceLock::new();
    BYTES.get_or_init(|| {
        let mut v: Vec<usize> = (format::OFF_ACTIVATIONS..HEADER_LEN).collect();
        for s in &format::INT8 {
            for span in [s.bias, s.weight_scale, s.multiplier, s.shift] {
                v.extend(span.offset..span.end());
            }
        }
        v
    })
}

/// Load, and if it loads, run both paths: nothing may panic.
fn exercise(bytes: &[u8]) -> bool {
    let Ok(plan) = Plan::from_blob(bytes) else {
        return false;
    };
    let state = random_state(&mut ChaCha8Rng::seed_from_u64(1));
    let mut arena = Arena::new();
    let reference = plan.forward_i8_with(Int8Kernel::Reference, &state, &mut arena);
    for kernel in [Int8Kernel::PackedPairs, Int8Kernel::Wide] {
        let fast = plan.forward_i8_with(kernel, &state, &mut arena);
        assert_eq!(fast.raw, reference.raw, "{kernel:?}");
    }
    let packed = PackedPlan::new(plan).forward_i8(&state);
    assert_eq!(packed.raw, reference.raw, "PackedPlan");
    let _ = plan.forward_f32(&state, &mut arena);
    true
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn arbitrary_bytes_are_refused(bytes in proptest::collection::vec(any::<u8>(), 0..4096)) {
        prop_assert!(Plan::from_blob(&bytes).is_err());
    }

    #[test]
    fn valid_header_then_garbage_is_refused(tail in proptest::collection::vec(any::<u8>(), 0..4096)) {
        let mut bytes = blob(false)[..HEADER_LEN].to_vec();
        bytes.extend(tail);
        prop_assert!(Plan::from_blob(&bytes).is_err());
    }

    #[test]
    fn mutations_never_panic(
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        with_float in any::<bool>(),
        reseal in any::<bool>(),
    ) {
        let mut bytes = blob(with_float).to_vec();
        for (at, value) in &edits {
            let i = at.index(bytes.len());
            bytes[i] = *value;
        }
        if reseal {
            seal_crc(&mut bytes);
        }
        exercise(&bytes);
    }

    #[test]
    fn parameter_mutations_with_valid_crc_never_panic(
        edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
    ) {
        let params = parameter_bytes();
        let mut bytes = blob(false).to_vec();
        for (at, value) in &edits {
            bytes[params[at.index(params.len())]] = *value;
        }
        seal_crc(&mut bytes);
        exercise(&bytes);
    }
}
