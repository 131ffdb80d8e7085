//! Impaired radio link: a pure, seeded packet scheduler (no clock, no I/O of its own).
//!
//! Packets go through, in order: a token-bucket bandwidth cap with a bounded queue (tail drop), loss
//! (Bernoulli, or Gilbert–Elliott bursts), latency with jitter (order kept unless a packet is picked for
//! reordering, which delays it by `reorder_delay_ms`), duplication and single-bit corruption. Time is passed in
//! (microseconds), so the same scheduler drives the UDP forwarder in wall-clock time, the
//! [`crate::impaired_link::ImpairedLink`] middleware in tokio time, and tests in simulated time.

use std::collections::BinaryHeap;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

/// Gilbert–Elliott two-state burst loss.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GilbertElliott {
    /// Probability per packet of going from the good to the bad state.
    pub p_good_to_bad: f64,
    /// Probability per packet of going from the bad to the good state.
    pub p_bad_to_good: f64,
    /// Loss probability in the good state.
    pub loss_good: f64,
    /// Loss probability in the bad state.
    pub loss_bad: f64,
}

impl GilbertElliott {
    /// Long-run loss rate of the chain.
    pub fn mean_loss(&self) -> f64 {
        let pi_bad = self.p_good_to_bad / (self.p_good_to_bad + self.p_bad_to_good);
        pi_bad * self.loss_bad + (1.0 - pi_bad) * self.loss_good
    }
}

/// What the link does to packets. All defaults are "perfect link".
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkImpairment {
    /// Bernoulli loss probability (ignored when `burst` is set).
    pub loss: f64,
    /// Burst loss model, replacing `loss`.
    pub burst: Option<GilbertElliott>,
    /// One-way latency, milliseconds.
    pub latency_ms: f64,
    /// Latency jitter σ, milliseconds (order is kept).
    pub jitter_ms: f64,
    /// Probability that a packet is held back and delivered out of order.
    pub reorder: f64,
    /// Extra delay of a reordered packet, milliseconds.
    pub reorder_delay_ms: f64,
    /// Probability that a packet is delivered twice.
    pub duplicate: f64,
    /// Probability that a packet has one bit flipped.
    pub corrupt: f64,
    /// Bandwidth cap in bits per second (0 = unlimited).
    pub bandwidth_bps: f64,
    /// Token bucket depth, bytes.
    pub bucket_bytes: f64,
    /// Longest queue before tail drop, bytes.
    pub queue_limit_bytes: f64,
}

impl Default for LinkImpairment {
    fn default() -> Self {
        Self {
            loss: 0.0,
            burst: None,
            latency_ms: 0.0,
            jitter_ms: 0.0,
            reorder: 0.0,
            reorder_delay_ms: 20.0,
            duplicate: 0.0,
            corrupt: 0.0,
            bandwidth_bps: 0.0,
            bucket_bytes: 2048.0,
            queue_limit_bytes: 65536.0,
        }
    }
}

impl LinkImpairment {
    /// Checks probabilities and non-negative durations.
    pub fn validate(&self) -> Result<(), String> {
        let probs = [
            ("loss", self.loss),
            ("reorder", self.reorder),
            ("duplicate", self.duplicate),
            ("corrupt", self.corrupt),
        ];
        let ge = self.burst.map(|b| {
            [
                ("burst.p_good_to_bad", b.p_good_to_bad),
                ("burst.p_bad_to_good", b.p_bad_to_good),
                ("burst.loss_good", b.loss_good),
                ("burst.loss_bad", b.loss_bad),
            ]
        });
        for (name, p) in probs.iter().chain(ge.iter().flatten()) {
            if !(0.0..=1.0).contains(p) {
                return Err(format!("{name} = {p} is not a probability"));
            }
        }
        if let Some(b) = self.burst
            && b.p_good_to_bad + b.p_bad_to_good <= 0.0
        {
            return Err("burst: transition probabilities are both zero".into());
        }
        for (name, v) in [
            ("latency_ms", self.latency_ms),
            ("jitter_ms", self.jitter_ms),
            ("reorder_delay_ms", self.reorder_delay_ms),
            ("bandwidth_bps", self.bandwidth_bps),
            ("bucket_bytes", self.bucket_bytes),
            ("queue_limit_bytes", self.queue_limit_bytes),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} = {v} must be finite and ≥ 0"));
            }
        }
        Ok(())
    }
}

/// What the link did, counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LinkCounters {
    /// Packets offered.
    pub offered: u64,
    /// Bytes offered.
    pub offered_bytes: u64,
    /// Dropped by the queue limit.
    pub queue_dropped: u64,
    /// Lost on the air.
    pub lost: u64,
    /// Delivered out of order on purpose.
    pub reordered: u64,
    /// Extra copies made.
    pub duplicated: u64,
    /// Packets with a flipped bit.
    pub corrupted: u64,
    /// Packets handed out by [`ImpairedChannel::poll`].
    pub delivered: u64,
}

/// Counters of both directions of a link (the forwarder's and the [`crate::impaired_link::ImpairedLink`]'s).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct DuplexCounters {
    /// Towards the far end (listen → forward; middleware sends → inner link).
    pub uplink: LinkCounters,
    /// Back from the far end.
    pub downlink: LinkCounters,
}

#[derive(Debug, PartialEq, Eq)]
struct Pending {
    deliver_at_us: u64,
    seq: u64,
    bytes: Vec<u8>,
}

impl Ord for Pending {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        // Min-heap on (time, seq).
        (other.deliver_at_us, other.seq).cmp(&(self.deliver_at_us, self.seq))
    }
}
impl PartialOrd for Pending {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

/// One direction of an impaired link.
#[derive(Debug)]
pub struct ImpairedChannel {
    cfg: LinkImpairment,
    rng: ChaCha8Rng,
    bad_state: bool,
    tokens: f64,
    tokens_at_us: u64,
    last_departure_us: u64,
    last_delivery_us: u64,
    seq: u64,
    queue: BinaryHeap<Pending>,
    counters: LinkCounters,
}

impl ImpairedChannel {
    /// A channel with the given impairment, seeded.
    pub fn new(cfg: LinkImpairment, seed: u64) -> Self {
        Self {
            cfg,
            rng: ChaCha8Rng::seed_from_u64(seed),
            bad_state: false,
            tokens: cfg.bucket_bytes,
            tokens_at_us: 0,
            last_departure_us: 0,
            last_delivery_us: 0,
            seq: 0,
            queue: BinaryHeap::new(),
            counters: LinkCounters::default(),
        }
    }

    /// The counters so far.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// Offers a packet at time `now_us`.
    pub fn send(&mut self, now_us: u64, bytes: &[u8]) {
        self.counters.offered += 1;
        self.counters.offered_bytes += bytes.len() as u64;
        let depart_us = if self.cfg.bandwidth_bps > 0.0 {
            let rate = self.cfg.bandwidth_bps / 8.0 / 1e6; // bytes per µs
            let t0 = now_us.max(self.last_departure_us);
            let backlog_bytes = (t0 - now_us) as f64 * rate;
            if backlog_bytes + bytes.len() as f64 > self.cfg.queue_limit_bytes {
                self.counters.queue_dropped += 1;
                return;
            }
            let tokens =
                (self.tokens + (t0 - self.tokens_at_us) as f64 * rate).min(self.cfg.bucket_bytes);
            let need = bytes.len() as f64;
            let (depart, left) = if tokens >= need {
                (t0, tokens - need)
            } else {
                (t0 + ((need - tokens) / rate).ceil() as u64, 0.0)
            };
            self.tokens = left;
            self.tokens_at_us = depart;
            self.last_departure_us = depart;
            depart
        } else {
            now_us
        };
        let lost = match self.cfg.burst {
            Some(ge) => {
                let flip = if self.bad_state {
                    ge.p_bad_to_good
                } else {
                    ge.p_good_to_bad
                };
                if self.rng.random_bool(flip) {
                    self.bad_state = !self.bad_state;
                }
                let p = if self.bad_state {
                    ge.loss_bad
                } else {
                    ge.loss_good
                };
                self.rng.random_bool(p)
            }
            None => self.rng.random_bool(self.cfg.loss),
        };
        if lost {
            self.counters.lost += 1;
            return;
        }
        let jitter_us = if self.cfg.jitter_ms > 0.0 {
            Normal::new(0.0, self.cfg.jitter_ms * 1e3)
                .map(|n| n.sample(&mut self.rng))
                .unwrap_or(0.0)
        } else {
            0.0
        };
        let nominal = depart_us as f64 + self.cfg.latency_ms * 1e3 + jitter_us;
        let mut at_us = nominal.max(depart_us as f64) as u64;
        if self.rng.random_bool(self.cfg.reorder) {
            self.counters.reordered += 1;
            at_us += (self.cfg.reorder_delay_ms * 1e3) as u64;
        } else {
            at_us = at_us.max(self.last_delivery_us);
            self.last_delivery_us = at_us;
        }
        let mut data = bytes.to_vec();
        if !data.is_empty() && self.rng.random_bool(self.cfg.corrupt) {
            self.counters.corrupted += 1;
            let bit = self.rng.random_range(0..data.len() * 8);
            data[bit / 8] ^= 1 << (bit % 8);
        }
        if self.rng.random_bool(self.cfg.duplicate) {
            self.counters.duplicated += 1;
            self.push(at_us + 1000, data.clone());
        }
        self.push(at_us, data);
    }

    fn push(&mut self, deliver_at_us: u64, bytes: Vec<u8>) {
        self.seq += 1;
        self.queue.push(Pending {
            deliver_at_us,
            seq: self.seq,
            bytes,
        });
    }

    /// The next packet due at or before `now_us`, if any.
    pub fn poll(&mut self, now_us: u64) -> Option<Vec<u8>> {
        if self.queue.peek()?.deliver_at_us <= now_us {
            self.counters.delivered += 1;
            self.queue.pop().map(|p| p.bytes)
        } else {
            None
        }
    }

    /// When the next packet is due.
    pub fn next_delivery_us(&self) -> Option<u64> {
        self.queue.peek().map(|p| p.deliver_at_us)
    }

    /// Packets in flight.
    pub fn in_flight(&self) -> usize {
        self.queue.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(
        cfg: LinkImpairment,
        n: u64,
        gap_us: u64,
        size: usize,
    ) -> (ImpairedChannel, Vec<(u64, Vec<u8>)>) {
        let mut ch = ImpairedChannel::new(cfg, 42);
        let mut out = Vec::new();
        let mut t = 0;
        for i in 0..n {
            let mut pkt = vec![0u8; size];
            pkt[..8].copy_from_slice(&i.to_le_bytes());
            ch.send(t, &pkt);
            t += gap_us;
            while let Some(p) = ch.poll(t) {
                out.push((t, p));
            }
        }
        while let Some(at) = ch.next_delivery_us() {
            while let Some(p) = ch.poll(at) {
                out.push((at, p));
            }
        }
        (ch, out)
    }

    fn id(p: &[u8]) -> u64 {
        u64::from_le_bytes(p[..8].try_into().unwrap())
    }

    #[test]
    fn perfect_link_delivers_everything_in_order() {
        let (ch, out) = run(LinkImpairment::default(), 1000, 100, 32);
        assert_eq!(out.len(), 1000);
        assert!(out.iter().enumerate().all(|(i, (_, p))| id(p) == i as u64));
        assert_eq!(ch.counters().delivered, 1000);
    }

    #[test]
    fn bernoulli_loss_rate_within_tolerance() {
        let cfg = LinkImpairment {
            loss: 0.1,
            ..Default::default()
        };
        let (ch, out) = run(cfg, 20_000, 100, 32);
        let rate = 1.0 - out.len() as f64 / 20_000.0;
        // 3.5 σ of a binomial with p = 0.1, n = 20000 is 0.0075.
        assert!((rate - 0.1).abs() < 0.0075, "{rate}");
        assert_eq!(ch.counters().lost as usize, 20_000 - out.len());
    }

    #[test]
    fn gilbert_elliott_loss_is_bursty_with_the_right_mean() {
        let ge = GilbertElliott {
            p_good_to_bad: 0.01,
            p_bad_to_good: 0.1,
            loss_good: 0.0,
            loss_bad: 0.8,
        };
        let cfg = LinkImpairment {
            burst: Some(ge),
            ..Default::default()
        };
        let n = 100_000;
        let (_, out) = run(cfg, n, 100, 32);
        let mut got = vec![false; n as usize];
        for (_, p) in &out {
            got[id(p) as usize] = true;
        }
        let losses = got.iter().filter(|g| !**g).count() as f64;
        let rate = losses / n as f64;
        assert!(
            (rate - ge.mean_loss()).abs() < 0.015,
            "{rate} vs {}",
            ge.mean_loss()
        );
        // Bursty: P(loss | previous lost) far above the mean.
        let both = got.windows(2).filter(|w| !w[0] && !w[1]).count() as f64;
        let cond = both / losses;
        assert!(cond > 0.5, "conditional loss {cond}");
    }

    #[test]
    fn bandwidth_cap_limits_throughput() {
        let cfg = LinkImpairment {
            bandwidth_bps: 64_000.0,
            bucket_bytes: 300.0,
            queue_limit_bytes: 1e9,
            ..Default::default()
        };
        // Offer 200 kbit/s: 250-byte packets every 10 ms for 10 s.
        let (_, out) = run(cfg, 1000, 10_000, 250);
        assert_eq!(out.len(), 1000);
        let last = out.last().unwrap().0 as f64 / 1e6;
        let rate = 1000.0 * 250.0 * 8.0 / last;
        assert!((rate - 64_000.0).abs() / 64_000.0 < 0.05, "{rate}");
        // A bounded queue drops instead.
        let cfg = LinkImpairment {
            queue_limit_bytes: 4000.0,
            ..cfg
        };
        let (ch, out) = run(cfg, 1000, 10_000, 250);
        let delivered = out.len() as f64;
        assert!(ch.counters().queue_dropped > 500);
        assert!((delivered / 1000.0 - 0.32).abs() < 0.03, "{delivered}");
    }

    #[test]
    fn latency_jitter_reorder_duplicate_and_corrupt() {
        let cfg = LinkImpairment {
            latency_ms: 50.0,
            jitter_ms: 5.0,
            reorder: 0.05,
            reorder_delay_ms: 30.0,
            duplicate: 0.02,
            corrupt: 0.03,
            ..Default::default()
        };
        let n = 20_000u64;
        let mut ch = ImpairedChannel::new(cfg, 9);
        let mut delays = Vec::new();
        let mut ids = Vec::new();
        let mut flipped = 0;
        for i in 0..n {
            let t = i * 1000;
            let mut pkt = [0u8; 16];
            pkt[..8].copy_from_slice(&i.to_le_bytes());
            ch.send(t, &pkt);
            let _ = t;
        }
        let mut t = 0;
        while ch.in_flight() > 0 {
            t = ch.next_delivery_us().unwrap();
            while let Some(p) = ch.poll(t) {
                let i = id(&p);
                if p[8..] != [0u8; 8] || i >= n {
                    flipped += 1;
                    continue;
                }
                delays.push(t as f64 - (i * 1000) as f64);
                ids.push(i);
            }
        }
        let _ = t;
        let c = ch.counters();
        let tol = |k: u64, p: f64| {
            ((k as f64 / n as f64) - p).abs() < 4.0 * (p * (1.0 - p) / n as f64).sqrt()
        };
        assert!(tol(c.reordered, 0.05), "{c:?}");
        assert!(tol(c.duplicated, 0.02), "{c:?}");
        assert!(tol(c.corrupted, 0.03), "{c:?}");
        assert_eq!(c.delivered, n + c.duplicated);
        // Corrupted packets that hit the id or the zero tail are visible; roughly all of them are.
        assert!(flipped as u64 <= c.corrupted + c.corrupted / 5);
        let mut sorted = delays.clone();
        sorted.sort_by(f64::total_cmp);
        let median_ms = sorted[sorted.len() / 2] / 1e3;
        // Order is kept under jitter, so delays are the running maximum: median a little above the latency.
        assert!(
            (50.0..60.0).contains(&median_ms),
            "median delay {median_ms} ms"
        );
        let inversions = ids.windows(2).filter(|w| w[1] < w[0]).count();
        assert!(inversions > 100, "{inversions}");
    }
}
