//! The state window: tensor layout, oldest-first ordering, zero padding and tick continuity.
//!
//! Layout: `input[(plane * 10 + t) * 15 + cell]`, t = 0 oldest. 14 × 10 × 15 = 2 100 values.

use civs_firmware::config::{CELLS, INPUT_LEN, WINDOW};
use civs_firmware::congestion::NetworkLoad;
use civs_firmware::projection::Category;
use civs_firmware::window::{index, Continuity, Row, StateWindow};

fn row(psi: u8, marked_cell: usize, marked: Category) -> Row {
    let mut cells = [Category::Empty; CELLS];
    cells[marked_cell] = marked;
    Row {
        cells,
        psi: NetworkLoad::new(psi).unwrap(),
    }
}

fn tensor(w: &StateWindow) -> Vec<f32> {
    let mut input = [7.0f32; INPUT_LEN];
    w.write_input(&mut input);
    input.to_vec()
}

/// The tensor row `t` as (sum of the one-hot planes, value of the load plane in cell 0).
fn summary(input: &[f32], t: usize) -> (f32, f32) {
    let onehot: f32 = (0..13)
        .flat_map(|p| (0..CELLS).map(move |c| (p, c)))
        .map(|(p, c)| input[index(p, t, c)])
        .sum();
    (onehot, input[index(13, t, 0)])
}

#[test]
fn layout_is_planes_by_time_by_cells() {
    assert_eq!(INPUT_LEN, 2100);
    assert_eq!(index(0, 0, 0), 0);
    assert_eq!(index(0, 0, 14), 14);
    assert_eq!(index(0, 1, 0), 15);
    assert_eq!(index(1, 0, 0), 150);
    assert_eq!(index(13, 9, 14), 2099);
}

#[test]
fn an_empty_window_is_all_zeros() {
    assert!(tensor(&StateWindow::new()).iter().all(|&v| v == 0.0));
}

#[test]
fn one_row_fills_the_newest_time_step_only() {
    let mut w = StateWindow::new();
    // Cell 3 OccupiedBsm (id 4 → plane 3), the rest Empty (plane 0); ψ = 3 → (3 − 1)/4 = 0.5.
    assert_eq!(
        w.push(0, row(3, 3, Category::OccupiedBsm)),
        Continuity::Contiguous
    );
    let input = tensor(&w);
    assert_eq!(input[index(3, 9, 3)], 1.0);
    assert_eq!(input[index(0, 9, 3)], 0.0);
    assert_eq!(input[index(0, 9, 4)], 1.0);
    for cell in 0..CELLS {
        assert_eq!(input[index(13, 9, cell)], 0.5);
    }
    // 15 one-hot ones + 15 × 0.5 load, all in t = 9; t = 0..=8 are the zero padding.
    assert_eq!(input.iter().sum::<f32>(), 22.5);
    for t in 0..9 {
        assert_eq!(summary(&input, t), (0.0, 0.0));
    }
}

#[test]
fn rows_are_ordered_oldest_first_after_wrapping() {
    let mut w = StateWindow::new();
    for tick in 0..13u32 {
        // ψ cycles 1..=5; the marked cell is tick % 15 with category Occluded (plane 7).
        let psi = (tick % 5) as u8 + 1;
        w.push(tick, row(psi, tick as usize % CELLS, Category::Occluded));
    }
    let input = tensor(&w);
    // The window holds ticks 3..=12; t = 0 is tick 3.
    for t in 0..WINDOW {
        let tick = 3 + t as u32;
        let load = (tick % 5) as f32 / 4.0;
        assert_eq!(summary(&input, t), (15.0, load), "t = {t}");
        assert_eq!(input[index(7, t, tick as usize % CELLS)], 1.0, "t = {t}");
    }
    assert_eq!(w.last_tick(), Some(12));
}

#[test]
fn a_gap_of_k_ticks_stores_k_minus_one_missing_rows() {
    let mut w = StateWindow::new();
    w.push(0, row(2, 0, Category::Occupied));
    assert_eq!(
        w.push(3, row(4, 0, Category::Occupied)),
        Continuity::Skipped(2)
    );
    let input = tensor(&w);
    assert_eq!(summary(&input, 9), (15.0, 0.75)); // tick 3
    assert_eq!(summary(&input, 8), (0.0, 0.0)); // tick 2 missing
    assert_eq!(summary(&input, 7), (0.0, 0.0)); // tick 1 missing
    assert_eq!(summary(&input, 6), (15.0, 0.25)); // tick 0
    assert_eq!(summary(&input, 5), (0.0, 0.0)); // before the first push
}

#[test]
fn a_jump_past_the_window_leaves_only_the_new_row() {
    let mut w = StateWindow::new();
    for tick in 0..10 {
        w.push(tick, row(5, 0, Category::Occupied));
    }
    assert_eq!(
        w.push(u32::MAX, row(2, 0, Category::Occupied)),
        Continuity::Skipped(10)
    );
    let input = tensor(&w);
    assert_eq!(summary(&input, 9), (15.0, 0.25));
    assert!((0..9).all(|t| summary(&input, t) == (0.0, 0.0)));
}

#[test]
fn a_tick_that_does_not_follow_resets_the_window() {
    let mut w = StateWindow::new();
    for tick in 5..9 {
        w.push(tick, row(5, 0, Category::Occupied));
    }
    // Backwards.
    assert_eq!(w.push(2, row(2, 0, Category::Occupied)), Continuity::Reset);
    let input = tensor(&w);
    assert_eq!(summary(&input, 9), (15.0, 0.25));
    assert!((0..9).all(|t| summary(&input, t) == (0.0, 0.0)));
    // Repeated.
    assert_eq!(w.push(2, row(3, 0, Category::Occupied)), Continuity::Reset);
    assert_eq!(
        w.push(3, row(3, 0, Category::Occupied)),
        Continuity::Contiguous
    );
    assert_eq!(summary(&tensor(&w), 8), (15.0, 0.5));
}
