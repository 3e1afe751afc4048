//! conv1 of the host's scatter pass ([`super::packed`]) row by row, on the structure of the
//! state tensor: in a tick's row every cell has exactly one category (its plane holds `q(1)`, the
//! other twelve the zero point) and the load plane holds one value across the row (ψ).
//!
//! For such a row the category inputs contribute, at kernel row `ky`, the Empty plane's weights
//! summed over the row's cells plus, for each cell that is not Empty, its category's weights
//! minus Empty's:
//!
//! `Σ_x w[cat(x)][ky][kx] = Σ_x w[Empty][ky][kx] + Σ_{x: cat(x) ≠ Empty} (w[cat(x)] − w[Empty])[ky][kx]`
//!
//! with `kx = x + pad − ox·stride`. The first sum, and the load plane's row sum, depend only on
//! `(ky, ox)` and are prepared once ([`Conv1Rows::fill`]); the second runs over the non-Empty cells
//! only (about 4.5 of 15 in recorded states, against 15 category and 15 load inputs per row for
//! the tap-by-tap scatter). A row that does not have this structure is scattered tap by tap in
//! i32, and an all-zero row (a missing tick) adds nothing.
//!
//! Every sum is exact, so the accumulators are the reference kernels' bit for bit. The 16-bit
//! sums add with wrapping, so only their final values need to fit an i16 (the intermediate ones
//! are exact modulo 2^16): the category sum of an output value is `Σ w[cat(x)]` over the at most
//! 64 cells its kernel covers (`|·| ≤ 64 · 128 = 8,192`), and a load sum, kept per distinct
//! value, covers at most 8 rows of 8 weights (`≤ 8,192`).

use super::arch::CONV1;
use super::requant::quantize_input;
use super::TensorQuant;
use crate::config::{CATEGORIES, CELLS, INPUT_LEN, WINDOW};
use crate::window::StateWindow;

const OUT: usize = CONV1.out_channels;
const KH: usize = CONV1.kernel_h;
const KW: usize = CONV1.kernel_w;
const OW: usize = CONV1.out_w;
const POS: usize = CONV1.out_h * CONV1.out_w;
/// The Empty category's plane (Table I id 1).
const EMPTY: usize = 0;
/// The load plane, after the 13 category planes.
const LOAD: usize = CATEGORIES;
/// Distinct load values kept apart; a row with another one is scattered tap by tap. The load
/// plane takes ψ's four nonzero levels.
const VALUES: usize = 4;

/// A tick's row of one plane, padded to 16 lanes (the 16th is always 0), so that the checks
/// over a row's cells are whole vectors.
const LANES: usize = 16;
type Row = [i16; LANES];
const _: () = assert!(CELLS < LANES);

const _: () = assert!(CONV1.in_channels == CATEGORIES + 1 && CONV1.in_h == WINDOW);
const _: () = assert!(CONV1.in_w == CELLS);

/// conv1's weights prepared for the rows (see the module docs), 60 kB.
pub(crate) struct Conv1Rows {
    /// `delta[(k · KH + ky) · KW + kx][o]` = `w[o][k][ky][kx] − w[o][Empty][ky][kx]`.
    delta: [[i16; OUT]; CATEGORIES * KH * KW],
    /// `empty[ky][ox][o]` = Σ over the cells `x` with `kx = x + pad − ox·stride` in `0..KW` of
    /// `w[o][Empty][ky][kx]`.
    empty: [[[i16; OUT]; OW]; KH],
    /// The same sums for the load plane.
    load: [[[i16; OUT]; OW]; KH],
}

/// Per-pass sums: the category part (times `q(1) − z` at the end), the load plane's per distinct
/// value, and the rows without the structure in i32. 16 kB, on the stack.
struct Sums {
    category: [[i16; OUT]; POS],
    load: [[[i16; OUT]; POS]; VALUES],
    values: [i16; VALUES],
    distinct: usize,
    general: [[i32; OUT]; POS],
}

impl Sums {
    fn new() -> Self {
        Sums {
            category: [[0; OUT]; POS],
            load: [[[0; OUT]; POS]; VALUES],
            values: [0; VALUES],
            distinct: 0,
            general: [[0; OUT]; POS],
        }
    }

    /// The accumulators: `one` times the category sums, each load value times its sums, and
    /// the rows scattered tap by tap.
    fn finish(&self, one: i16, acc: &mut [[i32; OUT]; POS]) {
        let one = i32::from(one);
        for (pos, out) in acc.iter_mut().enumerate() {
            let (Some(cat), Some(gen)) = (self.category.get(pos), self.general.get(pos)) else {
                continue;
            };
            for ((a, &s), &g) in out.iter_mut().zip(cat).zip(gen) {
                *a = one * i32::from(s) + g;
            }
            for (load, &v) in self.load.iter().zip(&self.values).take(self.distinct) {
                if let Some(load) = load.get(pos) {
                    let v = i32::from(v);
                    for (a, &l) in out.iter_mut().zip(load) {
                        *a += v * i32::from(l);
                    }
                }
            }
        }
    }
}

impl Conv1Rows {
    pub(crate) const fn new() -> Self {
        Conv1Rows {
            delta: [[0; OUT]; CATEGORIES * KH * KW],
            empty: [[[0; OUT]; OW]; KH],
            load: [[[0; OUT]; OW]; KH],
        }
    }

    /// Prepare from conv1's OIHW weights (validated by the loader to be `OUT × taps` bytes).
    pub(crate) fn fill(&mut self, weights: &[u8]) {
        let w = |o: usize, c: usize, ky: usize, kx: usize| -> i16 {
            weights
                .get(((o * CONV1.in_channels + c) * KH + ky) * KW + kx)
                .map_or(0, |&b| i16::from(b as i8))
        };
        for k in 0..CATEGORIES {
            for ky in 0..KH {
                for kx in 0..KW {
                    if let Some(row) = self.delta.get_mut((k * KH + ky) * KW + kx) {
                        for (o, d) in row.iter_mut().enumerate() {
                            *d = w(o, k, ky, kx) - w(o, EMPTY, ky, kx);
                        }
                    }
                }
            }
        }
        for (ky, (empty, load)) in self.empty.iter_mut().zip(self.load.iter_mut()).enumerate() {
            for (ox, (empty, load)) in empty.iter_mut().zip(load.iter_mut()).enumerate() {
                for (o, (e, l)) in empty.iter_mut().zip(load.iter_mut()).enumerate() {
                    let (mut se, mut sl) = (0, 0);
                    for x in 0..CELLS {
                        if let Some(kx) = kernel_index(x, ox) {
                            se += w(o, EMPTY, ky, kx);
                            sl += w(o, LOAD, ky, kx);
                        }
                    }
                    (*e, *l) = (se, sl);
                }
            }
        }
    }

    /// conv1's int32 accumulators (without bias) `[pos][o]` for `input` quantised by `quant`
    /// into `acc`, using `rows` (conv1's transposed i8 weights, `[tap][o]`) for the rows without
    /// the structure. `None` if `q(1)` quantises to the zero point (no structure to use): the
    /// caller runs the tap-by-tap pass.
    pub(crate) fn accumulate(
        &self,
        input: &[f32; INPUT_LEN],
        quant: TensorQuant,
        rows: &[[i8; OUT]],
        acc: &mut [[i32; OUT]; POS],
    ) -> Option<()> {
        let z = quant.zero_point.clamp(-128, 127);
        let one = (i32::from(quantize_input(1.0, quant.scale, quant.zero_point)) - z) as i16;
        if one == 0 {
            return None;
        }
        let mut sums = Sums::new();
        // The centred inputs `[plane][tick][cell]`, read in memory order, and which ticks have
        // any nonzero one.
        let mut centred = [[[0i16; LANES]; WINDOW]; CATEGORIES + 1];
        let mut present = [false; WINDOW];
        for (plane, values) in centred.iter_mut().zip(input.chunks_exact(WINDOW * CELLS)) {
            let rows = plane.iter_mut().zip(values.chunks_exact(CELLS));
            for ((row, values), any) in rows.zip(present.iter_mut()) {
                *any |= centred_row(values, quant, one, row);
            }
        }
        for (y, &nonzero) in present.iter().enumerate() {
            // Row `y`'s centred inputs, `[plane][cell]`.
            let mut p = [[0i16; LANES]; CATEGORIES + 1];
            for (row, plane) in p.iter_mut().zip(&centred) {
                if let Some(r) = plane.get(y) {
                    *row = *r;
                }
            }
            if !nonzero {
                continue;
            }
            let added = structure(&p, one)
                .and_then(|(category, v)| self.add_row(&category, v, y, &mut sums));
            if added.is_none() {
                scatter_row(&p, y, rows, &mut sums.general);
            }
        }
        sums.finish(one, acc);
        Some(())
    }

    /// [`Conv1Rows::accumulate`] for the input tensor `window` writes
    /// ([`StateWindow::write_input`]), from its rows: each present row has the structure by
    /// construction (one category per cell, ψ across the row), so nothing is read back from the
    /// tensor. The same accumulators.
    pub(crate) fn accumulate_window(
        &self,
        window: &StateWindow,
        quant: TensorQuant,
        rows: &[[i8; OUT]],
        acc: &mut [[i32; OUT]; POS],
    ) -> Option<()> {
        let z = quant.zero_point.clamp(-128, 127);
        let centred =
            |v: f32| (i32::from(quantize_input(v, quant.scale, quant.zero_point)) - z) as i16;
        let one = centred(1.0);
        if one == 0 {
            return None;
        }
        let mut sums = Sums::new();
        for y in 0..WINDOW {
            let Some(row) = window.row(y) else { continue };
            let mut category = [0u8; LANES];
            for (k, cell) in category.iter_mut().zip(&row.cells) {
                *k = cell.table_id() - 1;
            }
            let v = centred(row.psi.plane_value());
            if self.add_row(&category, v, y, &mut sums).is_none() {
                // More load levels than kept apart (ψ has four nonzero ones): tap by tap.
                let mut p = [[0i16; LANES]; CATEGORIES + 1];
                for (x, &k) in category.iter().take(CELLS).enumerate() {
                    if let Some(slot) = p.get_mut(usize::from(k)).and_then(|r| r.get_mut(x)) {
                        *slot = one;
                    }
                    if let Some(slot) = p.get_mut(LOAD).and_then(|r| r.get_mut(x)) {
                        *slot = v;
                    }
                }
                scatter_row(&p, y, rows, &mut sums.general);
            }
        }
        sums.finish(one, acc);
        Some(())
    }

    /// Add row `y`, its cells' categories (plane numbers) and its centred load value `v`, to
    /// `sums`; `None`, adding nothing, when `v` would be a fifth distinct load value.
    fn add_row(&self, category: &[u8; LANES], v: i16, y: usize, sums: &mut Sums) -> Option<()> {
        let slot = if v == 0 {
            None
        } else {
            match sums.values.iter().take(sums.distinct).position(|&u| u == v) {
                Some(j) => Some(j),
                None if sums.distinct < VALUES => {
                    let j = sums.distinct;
                    *sums.values.get_mut(j)? = v;
                    sums.distinct += 1;
                    Some(j)
                }
                None => return None,
            }
        };

        let (oy0, oy1) = covering_rows(y);
        for oy in oy0..oy1 {
            let ky = y + CONV1.pad - oy * CONV1.stride;
            let base = oy * OW;
            let (Some(empty), Some(load_sums)) = (self.empty.get(ky), self.load.get(ky)) else {
                continue;
            };
            if let Some(out) = sums.category.get_mut(base..base + OW) {
                add_rows(out, empty);
            }
            if let Some(out) = slot
                .and_then(|j| sums.load.get_mut(j))
                .and_then(|l| l.get_mut(base..base + OW))
            {
                add_rows(out, load_sums);
            }
            for (x, &k) in category.iter().take(CELLS).enumerate() {
                let k = usize::from(k);
                if k == EMPTY {
                    continue;
                }
                let (ox0, ox1) = covering_cols(x);
                let deltas = self.delta.get((k * KH + ky) * KW..);
                let (Some(deltas), Some(out)) = (deltas, sums.category.get_mut(base..base + OW))
                else {
                    continue;
                };
                for ox in ox0..ox1 {
                    let kx = x + CONV1.pad - ox * CONV1.stride;
                    if let (Some(d), Some(s)) = (deltas.get(kx), out.get_mut(ox)) {
                        for (s, &d) in s.iter_mut().zip(d) {
                            *s = s.wrapping_add(d);
                        }
                    }
                }
            }
        }
        Some(())
    }
}

/// The structure of a row given as its centred inputs `p` (see the module docs): each cell's
/// category (plane number) and the load value, or `None` if it has not the structure.
fn structure(p: &[Row; CATEGORIES + 1], one: i16) -> Option<([u8; LANES], i16)> {
    // Each cell: exactly one category input, equal to `one` (counted over whole rows).
    let mut count = [0u8; LANES];
    let mut other = [0u8; LANES];
    let mut category = [0u8; LANES];
    for (c, plane) in p.iter().take(CATEGORIES).enumerate() {
        let c = c as u8;
        let lanes = count
            .iter_mut()
            .zip(other.iter_mut())
            .zip(category.iter_mut());
        for (((n, o), k), &v) in lanes.zip(plane) {
            let set = u8::from(v != 0);
            *n += set;
            *o |= set & u8::from(v != one);
            *k = k.wrapping_add(c * set);
        }
    }
    let cells = count.iter().zip(&other).take(CELLS);
    if cells.fold(false, |bad, (&n, &o)| bad | (n != 1) | (o != 0)) {
        return None;
    }
    // The load plane: one value across the row.
    let load = p.get(LOAD)?;
    let v = load.first().copied().unwrap_or(0);
    if load.iter().take(CELLS).any(|&l| l != v) {
        return None;
    }
    Some((category, v))
}

/// Row `values` (one plane, one tick) centred into `out`; whether any is nonzero. 0.0 (and NaN)
/// quantise to the zero point (`p = 0`), 1.0 to `one`; a row of other values is quantised value
/// by value as [`quantize_input`] does, once if they are all the same (the load plane).
fn centred_row(values: &[f32], quant: TensorQuant, one: i16, out: &mut Row) -> bool {
    const ONE: u32 = 0x3f80_0000;
    let mut bits = [0u32; CELLS];
    for (b, v) in bits.iter_mut().zip(values) {
        *b = v.to_bits();
    }
    let binary = bits
        .iter()
        .fold(true, |all, &b| all & ((b << 1 == 0) | (b == ONE)));
    if binary {
        let mut any = 0;
        for (p, &b) in out.iter_mut().zip(&bits) {
            *p = one & -i16::from(b == ONE);
            any |= *p;
        }
        return any != 0;
    }
    let z = quant.zero_point.clamp(-128, 127);
    let centred = |v: f32| (i32::from(quantize_input(v, quant.scale, quant.zero_point)) - z) as i16;
    let first = bits.first().copied().unwrap_or(0);
    if bits.iter().all(|&b| b == first) {
        let p = centred(f32::from_bits(first));
        for slot in out.iter_mut().take(CELLS) {
            *slot = p;
        }
        return p != 0;
    }
    let mut any = 0;
    for (p, &b) in out.iter_mut().zip(&bits) {
        *p = centred(f32::from_bits(b));
        any |= *p;
    }
    any != 0
}

/// `out[i] += add[i]` lane by lane, wrapping (exact: see the module docs).
fn add_rows(out: &mut [[i16; OUT]], add: &[[i16; OUT]; OW]) {
    for (o, a) in out.iter_mut().zip(add) {
        for (o, &a) in o.iter_mut().zip(a) {
            *o = o.wrapping_add(a);
        }
    }
}

/// Row `y`'s nonzero inputs scattered tap by tap into the i32 sums (`|p · w| ≤ 255 · 128`).
fn scatter_row(
    p: &[Row; CATEGORIES + 1],
    y: usize,
    rows: &[[i8; OUT]],
    general: &mut [[i32; OUT]; POS],
) {
    let (oy0, oy1) = covering_rows(y);
    for (c, plane) in p.iter().enumerate() {
        for (x, &v) in plane.iter().take(CELLS).enumerate() {
            if v == 0 {
                continue;
            }
            let (ox0, ox1) = covering_cols(x);
            for oy in oy0..oy1 {
                let ky = y + CONV1.pad - oy * CONV1.stride;
                for ox in ox0..ox1 {
                    let kx = x + CONV1.pad - ox * CONV1.stride;
                    let row = rows.get((c * KH + ky) * KW + kx);
                    if let (Some(row), Some(sum)) = (row, general.get_mut(oy * OW + ox)) {
                        for (a, &w) in sum.iter_mut().zip(row) {
                            *a = a.wrapping_add(i32::from(v.wrapping_mul(i16::from(w))));
                        }
                    }
                }
            }
        }
    }
}

/// conv1's output rows whose kernel covers input row `y`.
fn covering_rows(y: usize) -> (usize, usize) {
    CONV1.covering_rows(y)
}

/// conv1's output columns whose kernel covers cell `x`.
fn covering_cols(x: usize) -> (usize, usize) {
    CONV1.covering_cols(x)
}

/// The kernel column that output column `ox` applies to cell `x`, if its kernel covers it.
fn kernel_index(x: usize, ox: usize) -> Option<usize> {
    (x + CONV1.pad)
        .checked_sub(ox * CONV1.stride)
        .filter(|&kx| kx < KW)
}
