//! Seeded random streams. Randomness enters the simulator only through these.
//!
//! One master seed gives independent ChaCha8 streams (one per purpose), so that, for
//! example, changing the UAV noise does not shift the target's random walk.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The purposes that draw random numbers inside an environment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Placement of obstacles, UAVs and targets at reset.
    Reset = 0,
    /// The acceleration noise ε of eq. 35.
    UavNoise = 1,
    /// Target escape randomness (random walk, randomized strategy).
    Target = 2,
    /// Scripted UAV policies (the `random` team).
    Policy = 3,
}

/// A ChaCha8 generator for `stream` of `seed`.
pub fn stream(seed: u64, which: Stream) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(which as u64);
    rng
}

/// SplitMix64 step: derives well-mixed child seeds (episode seeds of a batch, for example).
pub fn mix_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed
        ^ index
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0x632B_E59B_D9B4_E019);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A standard normal sample (Box–Muller; portable and bit-reproducible).
pub fn normal(rng: &mut ChaCha8Rng) -> f64 {
    // u1 in (0, 1] so that ln(u1) is finite.
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// A stream of standard normal samples that uses both values of each Box–Muller pair
/// (half the `ln`/`sqrt` cost of [`normal`]); bit-reproducible like its generator.
#[derive(Debug, Clone)]
pub struct NormalStream {
    rng: ChaCha8Rng,
    spare: Option<f64>,
}

impl NormalStream {
    /// A normal stream over `rng`.
    pub fn new(rng: ChaCha8Rng) -> Self {
        Self { rng, spare: None }
    }

    /// The next standard normal sample.
    #[inline]
    pub fn sample(&mut self) -> f64 {
        if let Some(z) = self.spare.take() {
            return z;
        }
        let (c, s) = normal_pair(&mut self.rng);
        self.spare = Some(s);
        c
    }
}

/// Two independent standard normal samples from one Box–Muller pair `(r·cos θ, r·sin θ)`
/// (what [`NormalStream`] hands out in that order).
pub fn normal_pair(rng: &mut ChaCha8Rng) -> (f64, f64) {
    let u1: f64 = 1.0 - rng.random::<f64>();
    let u2: f64 = rng.random::<f64>();
    let r = (-2.0 * u1.ln()).sqrt();
    let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
    (r * c, r * s)
}

/// A uniform sample in [lo, hi).
pub fn uniform(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// The exact position of a ChaCha8 generator (seed, stream, word position), so a checkpoint
/// can restore a stream bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct RngState {
    /// The 32-byte key.
    pub seed: [u8; 32],
    /// The stream id.
    pub stream: u64,
    /// Words consumed (ChaCha's 128-bit word position, as a decimal string in JSON).
    #[serde(with = "u128_string")]
    pub word_pos: u128,
}

mod u128_string {
    use serde::{Deserialize, Deserializer, Serializer};
    pub fn serialize<S: Serializer>(v: &u128, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&v.to_string())
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<u128, D::Error> {
        String::deserialize(d)?
            .parse()
            .map_err(serde::de::Error::custom)
    }
}

impl RngState {
    /// Where `rng` stands.
    pub fn capture(rng: &ChaCha8Rng) -> Self {
        Self {
            seed: rng.get_seed(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos(),
        }
    }

    /// A generator at exactly this position.
    pub fn restore(&self) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::from_seed(self.seed);
        rng.set_stream(self.stream);
        rng.set_word_pos(self.word_pos);
        rng
    }
}

/// The state of a [`NormalStream`]: its generator and the cached second value of a pair.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NormalStreamState {
    /// The generator.
    pub rng: RngState,
    /// The unused half of the last Box–Muller pair.
    pub spare: Option<f64>,
}

impl NormalStream {
    /// Where the stream stands.
    pub fn capture(&self) -> NormalStreamState {
        NormalStreamState {
            rng: RngState::capture(&self.rng),
            spare: self.spare,
        }
    }

    /// A stream at exactly `state`.
    pub fn restore(state: &NormalStreamState) -> Self {
        Self {
            rng: state.rng.restore(),
            spare: state.spare,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn captured_streams_continue_bit_for_bit() {
        let mut a = stream(7, Stream::Policy);
        for _ in 0..13 {
            a.random::<u32>();
        }
        let mut b = RngState::capture(&a).restore();
        let json = serde_json::to_string(&RngState::capture(&a)).unwrap();
        let mut c = serde_json::from_str::<RngState>(&json).unwrap().restore();
        for _ in 0..100 {
            let x = a.random::<u64>();
            assert_eq!(x, b.random::<u64>());
            assert_eq!(x, c.random::<u64>());
        }
        let mut n = NormalStream::new(stream(3, Stream::Target));
        n.sample();
        let mut m = NormalStream::restore(&n.capture());
        for _ in 0..9 {
            assert_eq!(n.sample().to_bits(), m.sample().to_bits());
        }
    }
}
