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

#[test]
fn the_compact_encoding_is_table_ids_then_psi_per_row_and_zeros_for_missing_rows() {
    let mut w = StateWindow::new();
    // Ticks 7 and 9: tick 8 is a missing row, and the seven rows before 7 are missing too.
    w.push(
        7,
        row(3, 4, Category::from_table_id(9).expect("id 9 exists")),
    );
    w.push(
        9,
        row(5, 14, Category::from_table_id(13).expect("id 13 exists")),
    );
    let bytes = w.to_compact();
    assert_eq!(bytes.len(), WINDOW * (CELLS + 1));
    // Rows 0..=6 and row 8 are missing: all zeros.
    for t in (0..7).chain([8]) {
        assert!(
            bytes[t * 16..(t + 1) * 16].iter().all(|&b| b == 0),
            "row {t}"
        );
    }
    // Row 7 (tick 7): Empty (1) everywhere but cell 4 (9), then ψ = 3.
    let mut expected = [1u8; 16];
    expected[4] = 9;
    expected[15] = 3;
    assert_eq!(bytes[7 * 16..8 * 16], expected);
    // Row 9 (tick 9): cell 14 is 13, ψ = 5.
    let mut expected = [1u8; 16];
    expected[14] = 13;
    expected[15] = 5;
    assert_eq!(bytes[9 * 16..10 * 16], expected);
    // Decoded by the firmware, it writes the same input tensor.
    let back = StateWindow::from_compact(&bytes).expect("valid bytes");
    assert_eq!(tensor(&back), tensor(&w));
    assert_eq!(back.to_compact(), bytes);
}

#[test]
fn a_compact_state_with_a_byte_out_of_range_is_refused_with_its_place() {
    let mut w = StateWindow::new();
    w.push(
        0,
        row(2, 0, Category::from_table_id(1).expect("id 1 exists")),
    );
    let mut bytes = w.to_compact();
    bytes[9 * 16 + 3] = 14; // no Table I id 14
    let err = StateWindow::from_compact(&bytes).expect_err("14 is no category");
    assert_eq!(
        err,
        civs_firmware::window::CompactError::BadByte {
            row: 9,
            byte: 3,
            value: 14
        }
    );
    let mut bytes = w.to_compact();
    bytes[9 * 16 + 15] = 6; // ψ has 5 levels
    let err = StateWindow::from_compact(&bytes).expect_err("ψ 6 does not exist");
    assert!(err.to_string().contains("row 9 byte 15 is 6"), "{err}");
}
