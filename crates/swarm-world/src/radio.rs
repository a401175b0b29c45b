//! The radio medium: takes what vehicles send, decides per recipient whether and when it
//! arrives (the link class's delay and loss), and hands each vehicle its due messages.
//!
//! Every random decision draws from its own seeded stream (one per link class and
//! impairment), so changing one figure does not reshuffle the others.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;
use swarm_model::radio::{Delivery, LinkClass, Payload};
use swarm_scenario::{LinkConfig, RadioConfig};

/// A 64-bit seed for the stream `name` of a run seeded with `seed` (splitmix64 over an
/// FNV-1a hash of the name): independent streams, stable across versions.
pub fn stream_seed(seed: u64, name: &str) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h ^= b as u64;
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    let mut z = seed ^ h;
    z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Message counts of one link class (one count per sender → recipient copy).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct LinkStats {
    pub sent: u64,
    pub delivered: u64,
    pub dropped: u64,
}

struct Link {
    cfg: LinkConfig,
    loss_rng: ChaCha8Rng,
}

/// The medium between all vehicles of a run.
pub struct Radio {
    dt_s: f64,
    links: [Link; 2],
    stats: [LinkStats; 2],
    seq: u64,
    /// Per recipient (dense index): (delivery tick, sequence) → message.
    queues: Vec<BTreeMap<(u64, u64), Delivery>>,
}

fn class_index(c: LinkClass) -> usize {
    match c {
        LinkClass::UavToUgv => 0,
        LinkClass::UgvToUgv => 1,
    }
}

impl Radio {
    pub fn new(cfg: &RadioConfig, seed: u64, n_vehicles: usize, dt_s: f64) -> Self {
        let link = |c: LinkConfig, name: &str| Link {
            cfg: c,
            loss_rng: ChaCha8Rng::seed_from_u64(stream_seed(seed, &format!("radio/{name}/loss"))),
        };
        Self {
            dt_s,
            links: [
                link(cfg.uav_to_ugv, LinkClass::UavToUgv.name()),
                link(cfg.ugv_to_ugv, LinkClass::UgvToUgv.name()),
            ],
            stats: [LinkStats::default(); 2],
            seq: 0,
            queues: (0..n_vehicles).map(|_| BTreeMap::new()).collect(),
        }
    }

    /// Sends `payload` from `sender` at tick `tick` to `recipient` over link class `class`.
    pub fn send(&mut self, class: LinkClass, sender: u16, recipient: u16, tick: u64, payload: Payload) {
        let ci = class_index(class);
        let link = &mut self.links[ci];
        self.stats[ci].sent += 1;
        self.seq += 1;
        // Draw for every message so the stream does not depend on the loss figure's zero.
        let u: f64 = link.loss_rng.gen();
        if u < link.cfg.loss {
            self.stats[ci].dropped += 1;
            return;
        }
        let sent_s = tick as f64 * self.dt_s;
        let delivered_s = sent_s + link.cfg.delay_s;
        // Delivered at the first control step at or after its arrival, never the same step.
        let due = ((delivered_s / self.dt_s) - 1e-9).ceil().max(0.0) as u64;
        let due = due.max(tick + 1);
        if let Some(q) = self.queues.get_mut(recipient as usize) {
            q.insert(
                (due, self.seq),
                Delivery {
                    sender,
                    sent_s,
                    delivered_s,
                    payload,
                },
            );
            self.stats[ci].delivered += 1;
        }
    }

    /// Removes and returns the messages due for `recipient` at `tick`, in arrival order.
    pub fn take_due(&mut self, recipient: u16, tick: u64, out: &mut Vec<Delivery>) {
        let Some(q) = self.queues.get_mut(recipient as usize) else {
            return;
        };
        while let Some(entry) = q.first_entry() {
            if entry.key().0 > tick {
                break;
            }
            out.push(entry.remove());
        }
    }

    pub fn stats(&self) -> BTreeMap<String, LinkStats> {
        LinkClass::ALL
            .iter()
            .map(|c| (c.name().to_string(), self.stats[class_index(*c)]))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_model::Vector2;

    fn beacon() -> Payload {
        Payload::UavBeacon {
            vl: Vector2::zeros(),
            on_target: false,
        }
    }

    #[test]
    fn fixed_delay_is_honoured_to_the_tick() {
        let cfg = RadioConfig {
            uav_to_ugv: LinkConfig {
                delay_s: 0.5,
                loss: 0.0,
            },
            ugv_to_ugv: LinkConfig {
                delay_s: 0.1,
                loss: 0.0,
            },
        };
        let mut r = Radio::new(&cfg, 1, 3, 0.02);
        r.send(LinkClass::UavToUgv, 0, 1, 10, beacon());
        let mut out = Vec::new();
        r.take_due(1, 34, &mut out);
        assert!(out.is_empty());
        r.take_due(1, 35, &mut out);
        assert_eq!(out.len(), 1);
        assert!((out[0].sent_s - 0.2).abs() < 1e-12 && (out[0].delivered_s - 0.7).abs() < 1e-12);
    }

    #[test]
    fn bernoulli_loss_rate_and_same_seed_same_drops() {
        let cfg = RadioConfig {
            uav_to_ugv: LinkConfig {
                delay_s: 0.0,
                loss: 0.3,
            },
            ugv_to_ugv: LinkConfig::default(),
        };
        let n = 20_000u64;
        let run = |seed| {
            let mut r = Radio::new(&cfg, seed, 2, 0.02);
            let mut got = Vec::new();
            for k in 0..n {
                r.send(LinkClass::UavToUgv, 0, 1, k, beacon());
            }
            r.take_due(1, u64::MAX, &mut got);
            (
                r.stats()["uav_to_ugv"],
                got.iter().map(|d| d.sent_s.to_bits()).collect::<Vec<_>>(),
            )
        };
        let (s, a) = run(5);
        // 4.5 sigma of a binomial(n, 0.3)
        let sigma = (n as f64 * 0.3 * 0.7).sqrt();
        assert!(((s.dropped as f64) - 0.3 * n as f64).abs() < 4.5 * sigma, "{s:?}");
        assert_eq!(s.sent, n);
        assert_eq!(s.delivered + s.dropped, n);
        assert_eq!(run(5).1, a, "same seed, same drops");
        assert_ne!(run(6).1, a, "another seed, other drops");
    }
}
