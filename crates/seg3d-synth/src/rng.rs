//! The generator's random numbers: PCG32 (O'Neill's `pcg32`, XSH-RR output), seeded through
//! SplitMix64. Integer arithmetic only, and the floats derived from it use nothing but exact
//! IEEE operations, so a seed gives the same scene on every platform and compiler.

/// A PCG32 generator: 64-bit state, one of 2^63 streams, 32-bit outputs.
#[derive(Clone, Debug)]
pub struct Rng {
    state: u64,
    inc: u64,
}

const MULTIPLIER: u64 = 6364136223846793005;

/// SplitMix64's output function: spreads nearby seeds over the whole state space.
pub fn splitmix64(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

impl Rng {
    /// The generator for `seed` on stream `stream` (different streams are independent
    /// sequences, so e.g. the noise never shifts the scene layout).
    pub fn new(seed: u64, stream: u64) -> Rng {
        let mut r = Rng { state: 0, inc: (splitmix64(stream) << 1) | 1 };
        r.next_u32();
        r.state = r.state.wrapping_add(splitmix64(seed));
        r.next_u32();
        r
    }

    /// The next 32 random bits.
    pub fn next_u32(&mut self) -> u32 {
        let old = self.state;
        self.state = old.wrapping_mul(MULTIPLIER).wrapping_add(self.inc);
        let xorshifted = (((old >> 18) ^ old) >> 27) as u32;
        let rot = (old >> 59) as u32;
        xorshifted.rotate_right(rot)
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        ((self.next_u32() as u64) << 32) | self.next_u32() as u64
    }

    /// Uniform in [0, 1), 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi).
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.unit()
    }

    /// Uniform integer in [0, n) (`n > 0`), by rejection so that it is unbiased.
    pub fn below(&mut self, n: u32) -> u32 {
        assert!(n > 0, "below(0)");
        let zone = u32::MAX - u32::MAX % n;
        loop {
            let x = self.next_u32();
            if x < zone {
                return x % n;
            }
        }
    }

    /// Uniform integer in [lo, hi], inclusive.
    pub fn int_in(&mut self, lo: u32, hi: u32) -> u32 {
        lo + self.below(hi - lo + 1)
    }

    /// True with probability `p`.
    pub fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }

    /// Approximately standard normal: the sum of four uniforms, centred and scaled to unit
    /// variance (Irwin-Hall). Bounded by ±2√3, exact arithmetic only (no `ln` or `cos`, whose
    /// last bits differ between C libraries).
    pub fn normal(&mut self) -> f64 {
        const SQRT3: f64 = 1.732_050_807_568_877_2;
        let s = self.unit() + self.unit() + self.unit() + self.unit();
        (s - 2.0) * SQRT3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pcg32_matches_the_reference_sequence() {
        // pcg32_srandom(42, 54) from the PCG reference (pcg32-demo), whose seeding is
        // state = 0; inc = 2*54+1; step; state += 42; step.
        let mut r = Rng { state: 0, inc: (54 << 1) | 1 };
        r.next_u32();
        r.state = r.state.wrapping_add(42);
        r.next_u32();
        let got: Vec<u32> = (0..6).map(|_| r.next_u32()).collect();
        assert_eq!(got, [0xa15c02b7, 0x7b47f409, 0xba1d3330, 0x83d2f293, 0xbfa4784b, 0xcbed606e]);
    }

    #[test]
    fn unit_normal_and_below_stay_in_range() {
        let mut r = Rng::new(7, 0);
        let mut sum = 0.0;
        let mut sq = 0.0;
        for _ in 0..20000 {
            let u = r.unit();
            assert!((0.0..1.0).contains(&u));
            let n = r.normal();
            assert!(n.abs() <= 2.0 * 1.7320508075688772);
            sum += n;
            sq += n * n;
            assert!(r.below(3) < 3);
        }
        let mean = sum / 20000.0;
        let var = sq / 20000.0 - mean * mean;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "mean {mean} var {var}");
    }
}
