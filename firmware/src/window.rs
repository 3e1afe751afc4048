//! The state window (paper §III "State"): the last [`WINDOW`] ticks of circular projection and
//! network load, written as the Q-network's input tensor.
//!
//! # Tensor layout (`DESIGN.md` §3)
//! `input[(plane * WINDOW + t) * CELLS + cell]`, planes × time × cells, `t = 0` the oldest tick
//! and `t = WINDOW − 1` the newest:
//! - planes 0..=12: one-hot categories, plane `table_id − 1` is 1.0 in a cell of that category;
//! - plane 13: the network load `(ψ − 1) / 4` in every cell of that tick.
//!
//! # Missing history
//! A tick with no observation is a row of zeros in every plane (no category, load plane 0).
//! Before W ticks have been pushed, the missing oldest rows are such zero rows.
//!
//! # Tick numbers
//! [`StateWindow::push`] takes the tick number of the row:
//! - the first row, or `last + 1`: appended;
//! - a jump `last + k`, `k ≥ 2`: the `k − 1` skipped ticks are missing (zero) rows, then the row
//!   (a jump of W or more leaves only the new row);
//! - `tick ≤ last` (time went backwards or repeated: a new scenario, or a host restart): the
//!   history belongs to another timeline, so the window is cleared and the row starts it afresh.

use serde::{Deserialize, Serialize};

use crate::config::{CATEGORIES, CELLS, INPUT_LEN, WINDOW};
use crate::congestion::NetworkLoad;
use crate::projection::Category;

/// One tick of the state: the category of every cell and the network load.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Row {
    /// Cell categories, ring-major.
    pub cells: [Category; CELLS],
    /// Network load ψ.
    pub psi: NetworkLoad,
}

/// What [`StateWindow::push`] did with the tick number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Continuity {
    /// The first row, or the tick right after the last one.
    Contiguous,
    /// This many ticks were skipped and stored as missing rows (at most `WINDOW`).
    Skipped(u32),
    /// The tick did not follow the last one (`tick ≤ last`); the window was cleared.
    Reset,
}

/// A fixed ring buffer of the last [`WINDOW`] rows.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StateWindow {
    /// `rows[oldest]` is the oldest row; `None` is a missing (all-zero) row.
    rows: [Option<Row>; WINDOW],
    /// Index of the oldest row, where the next push goes.
    oldest: usize,
    /// Tick of the newest row pushed.
    last_tick: Option<u32>,
}

impl StateWindow {
    /// An empty window: every row missing.
    pub const fn new() -> Self {
        StateWindow {
            rows: [None; WINDOW],
            oldest: 0,
            last_tick: None,
        }
    }

    /// Forget all history.
    pub fn clear(&mut self) {
        *self = Self::new();
    }

    /// The tick of the newest row, if any.
    pub fn last_tick(&self) -> Option<u32> {
        self.last_tick
    }

    /// Append the row of `tick` (see the module docs for gaps and ticks going backwards).
    pub fn push(&mut self, tick: u32, row: Row) -> Continuity {
        let continuity = match self.last_tick {
            None => Continuity::Contiguous,
            Some(last) if tick <= last => {
                self.clear();
                Continuity::Reset
            }
            Some(last) => {
                let skipped = (tick - last - 1).min(WINDOW as u32);
                for _ in 0..skipped {
                    self.append(None);
                }
                if skipped == 0 {
                    Continuity::Contiguous
                } else {
                    Continuity::Skipped(skipped)
                }
            }
        };
        self.append(Some(row));
        self.last_tick = Some(tick);
        continuity
    }

    fn append(&mut self, row: Option<Row>) {
        if let Some(slot) = self.rows.get_mut(self.oldest) {
            *slot = row;
        }
        self.oldest = (self.oldest + 1) % WINDOW;
    }

    /// Row `t` of the tensor, `t = 0` the oldest; `None` when missing.
    pub fn row(&self, t: usize) -> Option<&Row> {
        self.rows
            .get((self.oldest + t) % WINDOW)
            .and_then(Option::as_ref)
    }

    /// Write the network input tensor (every element is overwritten).
    pub fn write_input(&self, input: &mut [f32; INPUT_LEN]) {
        input.fill(0.0);
        for t in 0..WINDOW {
            let Some(row) = self.row(t) else { continue };
            for (cell, category) in row.cells.iter().enumerate() {
                let plane = usize::from(category.table_id() - 1);
                if let Some(v) = input.get_mut(index(plane, t, cell)) {
                    *v = 1.0;
                }
            }
            let load = row.psi.plane_value();
            for cell in 0..CELLS {
                if let Some(v) = input.get_mut(index(CATEGORIES, t, cell)) {
                    *v = load;
                }
            }
        }
    }
}

/// Bytes of one row in the compact encoding: one per cell, then ψ.
pub const COMPACT_ROW: usize = CELLS + 1;
/// Bytes of a whole window in the compact encoding ([`StateWindow::to_compact`]).
pub const COMPACT_LEN: usize = WINDOW * COMPACT_ROW;

/// A window in its compact encoding: [`COMPACT_LEN`] bytes, rows oldest first, each row the 15
/// cells' Table I ids (1–13) then ψ (1–5); a missing row is all zeros. 160 bytes instead of the
/// tensor's 2,100 floats: what a replay buffer keeps.
pub type CompactState = [u8; COMPACT_LEN];

/// Why [`StateWindow::from_compact`] refused bytes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CompactError {
    /// Row `row`, byte `byte` holds `value`, which is no Table I id (cells) or ψ level (last byte),
    /// and the row is not all zeros (missing).
    BadByte {
        /// Row, 0 = oldest.
        row: usize,
        /// Byte within the row.
        byte: usize,
        /// The value found.
        value: u8,
    },
}

impl core::fmt::Display for CompactError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            CompactError::BadByte { row, byte, value } => write!(
                f,
                "compact state row {row} byte {byte} is {value}: cells take Table I ids 1-13, \
                 the last byte a network load 1-5, and a missing row is all zeros"
            ),
        }
    }
}

impl core::error::Error for CompactError {}

impl StateWindow {
    /// The window in its compact encoding (see [`CompactState`]).
    pub fn to_compact(&self) -> CompactState {
        let mut out = [0u8; COMPACT_LEN];
        for (t, chunk) in out.chunks_exact_mut(COMPACT_ROW).enumerate() {
            let Some(row) = self.row(t) else { continue };
            for (byte, category) in chunk.iter_mut().zip(row.cells.iter()) {
                *byte = category.table_id();
            }
            if let Some(last) = chunk.last_mut() {
                *last = row.psi.level();
            }
        }
        out
    }

    /// The window that [`StateWindow::to_compact`] encoded (its rows; the tick numbering is not
    /// part of a state, so the result has no last tick). Every byte is checked.
    pub fn from_compact(bytes: &CompactState) -> Result<StateWindow, CompactError> {
        let mut window = StateWindow::new();
        for (t, chunk) in bytes.chunks_exact(COMPACT_ROW).enumerate() {
            if chunk.iter().all(|&b| b == 0) {
                window.append(None);
                continue;
            }
            let mut row = Row::default();
            for (byte, (cell, &id)) in row.cells.iter_mut().zip(chunk.iter()).enumerate() {
                *cell = Category::from_table_id(id).ok_or(CompactError::BadByte {
                    row: t,
                    byte,
                    value: id,
                })?;
            }
            let psi = chunk.last().copied().unwrap_or(0);
            row.psi = NetworkLoad::new(psi).map_err(|_| CompactError::BadByte {
                row: t,
                byte: CELLS,
                value: psi,
            })?;
            window.append(Some(row));
        }
        Ok(window)
    }
}

impl Default for StateWindow {
    fn default() -> Self {
        Self::new()
    }
}

/// Index of `(plane, t, cell)` in the input tensor: `(plane * WINDOW + t) * CELLS + cell`.
pub const fn index(plane: usize, t: usize, cell: usize) -> usize {
    (plane * WINDOW + t) * CELLS + cell
}
