//! What happens to each datagram: dropped, or sent after `delay ± jitter`. Pure and seeded,
//! so a seed names one sequence of fates (which datagram gets which fate still depends on the
//! order in which the process's threads send).

use std::time::Duration;

use crate::config::Config;

/// One datagram's fate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fate {
    /// Never sent (the caller is told it was, as a kernel queue would).
    Drop,
    /// Sent after this long (zero: now, from the caller's thread).
    Send(Duration),
}

/// splitmix64 (Steele, Lea and Flood 2014): a few lines, no dependency, and every seed,
/// 0 included, gives a full-period sequence.
#[derive(Clone, Debug)]
struct SplitMix64(u64);

impl SplitMix64 {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1), from the top 53 bits.
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// Draws each datagram's fate: independent (Bernoulli) loss, as netem's plain `loss P`, and
/// a delay uniform in `[delay - jitter, delay + jitter]` clamped at 0. Jitter reorders
/// datagrams as netem's does: each is sent at its own due time, whatever was sent before it.
#[derive(Clone, Debug)]
pub struct Impairment {
    loss: f64,
    delay: f64,
    jitter: f64,
    rng: SplitMix64,
}

impl Impairment {
    /// The draws of `config`'s settings, from its seed.
    pub fn new(config: &Config) -> Self {
        Self {
            loss: config.loss,
            delay: config.delay.as_secs_f64(),
            jitter: config.jitter.as_secs_f64(),
            rng: SplitMix64(config.seed),
        }
    }

    /// The next datagram's fate. Two draws each time, whatever the settings, so a seed's
    /// sequence of drops stays the same with or without delay.
    pub fn decide(&mut self) -> Fate {
        let drop = self.rng.unit() < self.loss;
        let spread = self.rng.unit() * 2.0 - 1.0;
        if drop {
            return Fate::Drop;
        }
        let wait = (self.delay + self.jitter * spread).max(0.0);
        Fate::Send(Duration::from_secs_f64(wait))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(loss: f64, delay_ms: u64, jitter_ms: u64, seed: u64) -> Config {
        Config {
            loss,
            delay: Duration::from_millis(delay_ms),
            jitter: Duration::from_millis(jitter_ms),
            seed,
            report: None,
        }
    }

    fn fates(c: &Config, n: usize) -> Vec<Fate> {
        let mut imp = Impairment::new(c);
        (0..n).map(|_| imp.decide()).collect()
    }

    #[test]
    fn a_seed_names_one_sequence() {
        let c = config(0.2, 20, 5, 7);
        assert_eq!(fates(&c, 1000), fates(&c, 1000));
        assert_ne!(fates(&c, 1000), fates(&config(0.2, 20, 5, 8), 1000));
        // The drops do not depend on the delay settings.
        let dropped = |f: &[Fate]| -> Vec<bool> { f.iter().map(|x| *x == Fate::Drop).collect() };
        assert_eq!(
            dropped(&fates(&c, 1000)),
            dropped(&fates(&config(0.2, 0, 0, 7), 1000))
        );
    }

    #[test]
    fn loses_about_the_asked_fraction() {
        for loss in [0.0, 0.05, 0.2, 1.0] {
            let n = 100_000;
            let lost = fates(&config(loss, 0, 0, 3), n)
                .iter()
                .filter(|f| **f == Fate::Drop)
                .count() as f64
                / n as f64;
            // Four standard deviations of a binomial fraction, plus exactness at 0 and 1.
            let tol = 4.0 * (loss * (1.0 - loss) / n as f64).sqrt();
            assert!((lost - loss).abs() <= tol, "loss {loss}: {lost}");
        }
    }

    #[test]
    fn delays_stay_within_the_jitter_and_spread_over_it() {
        let f = fates(&config(0.0, 20, 5, 11), 10_000);
        let ms: Vec<f64> = f
            .iter()
            .map(|x| match x {
                Fate::Send(d) => d.as_secs_f64() * 1e3,
                Fate::Drop => panic!("nothing is dropped at loss 0"),
            })
            .collect();
        assert!(ms.iter().all(|m| (15.0..=25.0).contains(m)), "{ms:?}");
        let mean = ms.iter().sum::<f64>() / ms.len() as f64;
        assert!((mean - 20.0).abs() < 0.1, "mean {mean}");
        assert!(ms.iter().any(|m| *m < 15.5) && ms.iter().any(|m| *m > 24.5));
        // Without delay nothing waits; with jitter beyond the delay, never below zero.
        assert!(fates(&config(0.0, 0, 0, 1), 100)
            .iter()
            .all(|x| *x == Fate::Send(Duration::ZERO)));
        assert!(fates(&config(0.0, 1, 5, 1), 1000)
            .iter()
            .all(|x| matches!(x, Fate::Send(_))));
    }
}
