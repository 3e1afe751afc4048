//! Random *valid* input states, for calibration and tests: in every tick each cell has exactly one
//! of the 13 Table I categories (its one-hot plane holds 1), and the network-load plane holds
//! (ψ − 1)/4 for one ψ ∈ 1..=5 per tick, the same in every cell.

use civs_firmware::config::{CATEGORIES, CELLS, INPUT_LEN, WINDOW};
use rand::Rng;

/// Index of `(plane, tick, cell)` in the input tensor.
pub const fn input_index(plane: usize, tick: usize, cell: usize) -> usize {
    (plane * WINDOW + tick) * CELLS + cell
}

/// One random valid state drawn from `rng`.
pub fn random_state(rng: &mut impl Rng) -> [f32; INPUT_LEN] {
    let mut state = [0.0f32; INPUT_LEN];
    for tick in 0..WINDOW {
        for cell in 0..CELLS {
            let category = rng.gen_range(0..CATEGORIES);
            state[input_index(category, tick, cell)] = 1.0;
        }
        let psi: u8 = rng.gen_range(1..=5);
        let load = f32::from(psi - 1) / 4.0;
        for cell in 0..CELLS {
            state[input_index(CATEGORIES, tick, cell)] = load;
        }
    }
    state
}

/// `count` random valid states drawn from `rng`.
pub fn random_states(rng: &mut impl Rng, count: usize) -> Vec<[f32; INPUT_LEN]> {
    (0..count).map(|_| random_state(rng)).collect()
}

/// Compact states concatenated, as `civs train` writes `calibration.states` (160 bytes each): every
/// state checked by the firmware's decoder. A length that is no whole number of states, or a
/// state the firmware refuses, is an error naming the state.
pub fn compact_states(bytes: &[u8]) -> Result<Vec<civs_firmware::window::CompactState>, String> {
    use civs_firmware::window::{StateWindow, COMPACT_LEN};
    if !bytes.len().is_multiple_of(COMPACT_LEN) {
        return Err(format!(
            "{} bytes is not a whole number of {COMPACT_LEN}-byte compact states",
            bytes.len()
        ));
    }
    bytes
        .chunks_exact(COMPACT_LEN)
        .enumerate()
        .map(|(i, chunk)| {
            let mut state = [0u8; COMPACT_LEN];
            state.copy_from_slice(chunk);
            StateWindow::from_compact(&state)
                .map(|_| state)
                .map_err(|e| format!("state {i}: {e}"))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn one_category_per_cell_and_tick_and_constant_load() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let state = random_state(&mut rng);
        for tick in 0..WINDOW {
            for cell in 0..CELLS {
                let hot: Vec<usize> = (0..CATEGORIES)
                    .filter(|&p| state[input_index(p, tick, cell)] == 1.0)
                    .collect();
                assert_eq!(hot.len(), 1, "tick {tick} cell {cell}");
                let zeros = (0..CATEGORIES).filter(|&p| state[input_index(p, tick, cell)] == 0.0);
                assert_eq!(zeros.count(), CATEGORIES - 1);
            }
            let load = state[input_index(CATEGORIES, tick, 0)];
            assert!([0.0, 0.25, 0.5, 0.75, 1.0].contains(&load));
            for cell in 0..CELLS {
                assert_eq!(state[input_index(CATEGORIES, tick, cell)], load);
            }
        }
        // 150 ones in the category planes, and the load plane's sum is 15 × Σ_t load_t.
        assert_eq!(
            state[..CATEGORIES * WINDOW * CELLS].iter().sum::<f32>(),
            150.0
        );
    }
}
