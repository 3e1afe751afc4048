//! Counter-based random draws: each reception's uniform number is a hash of who, when and what,
//! so it does not depend on the order receptions are computed in, nor on threads.

use super::MessageKind;

/// SplitMix64's finaliser (Steele, Lea & Flood 2014): a bijective 64-bit mix whose outputs pass
/// BigCrush when fed a counter.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The uniform draw in `[0, 1)` of the reception of `kind` from `sender` at `receiver` in `tick`
/// of the run seeded `seed`.
#[inline]
pub fn reception_uniform(
    seed: u64,
    tick: u32,
    sender: u32,
    receiver: u32,
    kind: MessageKind,
) -> f64 {
    TickDraws::new(seed, tick, kind).uniform(sender, receiver)
}

/// The draws of one (run seed, tick, message kind): the first two rounds of the hash, done once,
/// so each reception costs one round. Identical to [`reception_uniform`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TickDraws(u64);

impl TickDraws {
    /// The stream of `kind` in `tick` of the run seeded `seed`.
    #[inline]
    pub fn new(seed: u64, tick: u32, kind: MessageKind) -> Self {
        let kind = match kind {
            MessageKind::Bsm => 1u64,
            MessageKind::Cpm => 2u64,
        };
        let a = mix(seed ^ 0xc1a5_5eed_0000_0000);
        TickDraws(mix(a ^ (((tick as u64) << 8) | kind)))
    }

    /// The uniform draw in `[0, 1)` of the reception from `sender` at `receiver`.
    #[inline]
    pub fn uniform(self, sender: u32, receiver: u32) -> f64 {
        // The top 53 bits as a double in [0, 1): exact.
        self.bits(sender, receiver) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// The same draw as an integer below 2⁵³: [`uniform`](Self::uniform) is it times 2⁻⁵³.
    #[inline]
    pub fn bits(self, sender: u32, receiver: u32) -> u64 {
        mix(self.0 ^ (((sender as u64) << 32) | receiver as u64)) >> 11
    }
}

/// `⌈p · 2⁵³⌉` (saturating; 0 for NaN): a draw is below `p` exactly when its
/// [`bits`](TickDraws::bits) are below this, `uniform(..) < p ⇔ bits(..) < threshold(p)`.
/// (The scaling by 2⁵³ is exact, and an integer is below a real number exactly when it is below
/// its ceiling.)
#[inline]
pub fn threshold(p: f64) -> u64 {
    (p * (1u64 << 53) as f64).ceil() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_uniform_and_depend_on_every_input() {
        // 10 bins of 100 000 draws: each bin expects 10 000 ± 95 (binomial σ); allow 5 σ.
        let mut bins = [0u32; 10];
        for r in 0..100_000u32 {
            let u = reception_uniform(1, 7, 3, r, MessageKind::Cpm);
            assert!((0.0..1.0).contains(&u));
            bins[(u * 10.0) as usize] += 1;
        }
        for (b, &n) in bins.iter().enumerate() {
            assert!((9_525..=10_475).contains(&n), "bin {b}: {n}");
        }
        let base = reception_uniform(1, 7, 3, 4, MessageKind::Cpm);
        assert_ne!(base, reception_uniform(2, 7, 3, 4, MessageKind::Cpm));
        assert_ne!(base, reception_uniform(1, 8, 3, 4, MessageKind::Cpm));
        assert_ne!(base, reception_uniform(1, 7, 4, 3, MessageKind::Cpm));
        assert_ne!(base, reception_uniform(1, 7, 3, 4, MessageKind::Bsm));
        assert_eq!(base, reception_uniform(1, 7, 3, 4, MessageKind::Cpm));
        let stream = TickDraws::new(1, 7, MessageKind::Cpm);
        assert_eq!(base.to_bits(), stream.uniform(3, 4).to_bits());
    }

    #[test]
    fn the_threshold_decides_as_the_uniform_does() {
        let stream = TickDraws::new(9, 3, MessageKind::Bsm);
        let draws: Vec<u64> = (0..500).map(|r| stream.bits(5, r)).collect();
        let scale = 1.0 / (1u64 << 53) as f64;
        // Probabilities at, just beside and between the draws themselves, and the extremes.
        let mut ps = vec![
            0.0,
            -0.0,
            -1.0,
            1.0,
            1.5,
            f64::INFINITY,
            f64::NAN,
            f64::MIN_POSITIVE,
            5e-324,
            scale,
        ];
        for (r, &b) in draws.iter().enumerate() {
            let u = b as f64 * scale;
            assert_eq!(u.to_bits(), stream.uniform(5, r as u32).to_bits());
            ps.extend([u, u.next_up(), u.next_down(), (u + 0.5) % 1.0]);
        }
        for &p in &ps {
            for (r, &b) in draws.iter().enumerate() {
                assert_eq!(
                    stream.uniform(5, r as u32) < p,
                    b < threshold(p),
                    "p = {p:e}, draw {b}"
                );
            }
        }
    }
}
