//! Impairment middleware over the protocol's [`Link`] trait: an [`ImpairedLink`] wraps any link (UDP,
//! in-memory, another middleware) and is a `Link` itself, so the firmware's and the companion's link code runs
//! unchanged over a lossy, slow, jittery radio.
//!
//! Both directions go through the same seeded scheduler as the UDP forwarder ([`ImpairedChannel`]: token-bucket
//! bandwidth cap with a bounded queue, Bernoulli or Gilbert–Elliott loss, latency and jitter, reordering,
//! duplication, bit corruption): one impairment model, two front ends. Sends go into the uplink channel and
//! reach the inner link when due; whatever the inner link receives goes through the downlink channel before
//! [`Link::recv`] returns it. Time is tokio's clock (`tokio::time::Instant`), so a test with a paused clock
//! runs in simulated time and is exactly reproducible for a seed.
//!
//! Three background tasks (uplink pump, downlink reader, downlink pump) run on the runtime the link was made
//! in; they stop when the link is dropped.

use std::io;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use sagscope_protocol::link::{Link, LinkFuture, MAX_LINK_CHUNK};
use tokio::sync::{Notify, mpsc};
use tokio::task::JoinHandle;
use tokio::time::Instant;

use crate::link::{DuplexCounters, ImpairedChannel, LinkImpairment};

/// What the middleware did: both directions' channel counters and the inner link's send failures.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct ImpairedLinkCounters {
    /// Per direction: `uplink` = our sends towards the inner link, `downlink` = what the inner link received.
    pub channels: DuplexCounters,
    /// Due uplink packets the inner link refused to send.
    pub inner_send_errors: u64,
}

/// State shared with the background tasks.
struct Shared {
    start: Instant,
    up: Mutex<ImpairedChannel>,
    down: Mutex<ImpairedChannel>,
    up_wake: Notify,
    down_wake: Notify,
    /// Set by the downlink reader when the inner link's `recv` failed: (kind, message).
    inner_closed: Mutex<Option<(io::ErrorKind, String)>>,
    inner_send_errors: AtomicU64,
}

impl Shared {
    fn now_us(&self) -> u64 {
        u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX)
    }
}

/// Locks a channel, recovering from a poisoned lock (the channel's state stays consistent between calls).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Due packets of a channel at `now_us` and when the next one is due.
fn take_due(ch: &Mutex<ImpairedChannel>, now_us: u64) -> (Vec<Vec<u8>>, Option<u64>) {
    let mut ch = lock(ch);
    let mut due = Vec::new();
    while let Some(p) = ch.poll(now_us) {
        due.push(p);
    }
    (due, ch.next_delivery_us())
}

/// Sleeps until `next_us` on the shared clock (or forever when `None`), or until woken.
async fn wait(shared: &Shared, wake: &Notify, next_us: Option<u64>) {
    match next_us {
        Some(at_us) => {
            let deadline = shared.start + Duration::from_micros(at_us);
            tokio::select! {
                _ = tokio::time::sleep_until(deadline) => {}
                _ = wake.notified() => {}
            }
        }
        None => wake.notified().await,
    }
}

/// A [`Link`] seen through an impaired radio.
pub struct ImpairedLink<L: Link + 'static> {
    inner: Arc<L>,
    shared: Arc<Shared>,
    delivered: tokio::sync::Mutex<mpsc::UnboundedReceiver<Vec<u8>>>,
    tasks: Vec<JoinHandle<()>>,
}

impl<L: Link + 'static> ImpairedLink<L> {
    /// Wraps `inner` with the impairment `uplink` on sends and `downlink` on receives (channel seeds `seed` and
    /// `seed + 1`, as in the forwarder). Must be called inside a tokio runtime (an error otherwise); the link
    /// configurations must validate.
    pub fn new(
        inner: L,
        uplink: LinkImpairment,
        downlink: LinkImpairment,
        seed: u64,
    ) -> io::Result<Self> {
        for (name, cfg) in [("uplink", &uplink), ("downlink", &downlink)] {
            cfg.validate()
                .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, format!("{name}: {e}")))?;
        }
        let runtime = tokio::runtime::Handle::try_current()
            .map_err(|e| io::Error::other(format!("ImpairedLink needs a tokio runtime: {e}")))?;
        let inner = Arc::new(inner);
        let shared = Arc::new(Shared {
            start: Instant::now(),
            up: Mutex::new(ImpairedChannel::new(uplink, seed)),
            down: Mutex::new(ImpairedChannel::new(downlink, seed.wrapping_add(1))),
            up_wake: Notify::new(),
            down_wake: Notify::new(),
            inner_closed: Mutex::new(None),
            inner_send_errors: AtomicU64::new(0),
        });
        let (tx, rx) = mpsc::unbounded_channel();
        let tasks = vec![
            runtime.spawn(uplink_pump(Arc::clone(&inner), Arc::clone(&shared))),
            runtime.spawn(downlink_reader(Arc::clone(&inner), Arc::clone(&shared))),
            runtime.spawn(downlink_pump(Arc::clone(&shared), tx)),
        ];
        Ok(Self {
            inner,
            shared,
            delivered: tokio::sync::Mutex::new(rx),
            tasks,
        })
    }

    /// The same impairment both ways.
    pub fn symmetric(inner: L, cfg: LinkImpairment, seed: u64) -> io::Result<Self> {
        Self::new(inner, cfg, cfg, seed)
    }

    /// The counters so far.
    pub fn counters(&self) -> ImpairedLinkCounters {
        ImpairedLinkCounters {
            channels: DuplexCounters {
                uplink: lock(&self.shared.up).counters(),
                downlink: lock(&self.shared.down).counters(),
            },
            inner_send_errors: self.shared.inner_send_errors.load(Ordering::Relaxed),
        }
    }

    /// Packets in flight (uplink, downlink).
    pub fn in_flight(&self) -> (usize, usize) {
        (
            lock(&self.shared.up).in_flight(),
            lock(&self.shared.down).in_flight(),
        )
    }

    /// The wrapped link.
    pub fn inner(&self) -> &L {
        &self.inner
    }
}

impl<L: Link + 'static> Drop for ImpairedLink<L> {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

async fn uplink_pump<L: Link>(inner: Arc<L>, shared: Arc<Shared>) {
    loop {
        let (due, next) = take_due(&shared.up, shared.now_us());
        for p in due {
            if inner.send(&p).await.is_err() {
                shared.inner_send_errors.fetch_add(1, Ordering::Relaxed);
            }
        }
        wait(&shared, &shared.up_wake, next).await;
    }
}

async fn downlink_reader<L: Link>(inner: Arc<L>, shared: Arc<Shared>) {
    let mut buf = vec![0u8; MAX_LINK_CHUNK];
    loop {
        match inner.recv(&mut buf).await {
            Ok(n) => {
                let n = n.min(buf.len());
                let now_us = shared.now_us();
                lock(&shared.down).send(now_us, &buf[..n]);
            }
            Err(e) => {
                *lock(&shared.inner_closed) = Some((e.kind(), e.to_string()));
                shared.down_wake.notify_one();
                return;
            }
        }
        shared.down_wake.notify_one();
    }
}

async fn downlink_pump(shared: Arc<Shared>, tx: mpsc::UnboundedSender<Vec<u8>>) {
    loop {
        let (due, next) = take_due(&shared.down, shared.now_us());
        for p in due {
            if tx.send(p).is_err() {
                return; // the link is gone
            }
        }
        if next.is_none() && lock(&shared.inner_closed).is_some() {
            return; // drained after the inner link closed: dropping `tx` ends `recv`
        }
        wait(&shared, &shared.down_wake, next).await;
    }
}

impl<L: Link + 'static> Link for ImpairedLink<L> {
    fn send<'a>(&'a self, bytes: &'a [u8]) -> LinkFuture<'a, ()> {
        Box::pin(async move {
            let now_us = self.shared.now_us();
            lock(&self.shared.up).send(now_us, bytes);
            self.shared.up_wake.notify_one();
            Ok(())
        })
    }

    fn recv<'a>(&'a self, buf: &'a mut [u8]) -> LinkFuture<'a, usize> {
        Box::pin(async move {
            let chunk = self.delivered.lock().await.recv().await;
            match chunk {
                Some(chunk) => {
                    let len = chunk.len().min(buf.len());
                    buf[..len].copy_from_slice(&chunk[..len]);
                    Ok(len)
                }
                None => {
                    let why = lock(&self.shared.inner_closed).clone();
                    Err(match why {
                        Some((kind, msg)) => io::Error::new(kind, format!("inner link: {msg}")),
                        None => {
                            io::Error::new(io::ErrorKind::UnexpectedEof, "impaired link stopped")
                        }
                    })
                }
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::link::GilbertElliott;
    use sagscope_protocol::link::MemoryLink;

    /// A packet: its index, the index's complement, then zero padding (a flipped bit shows in any of them).
    fn packet(i: u64, size: usize) -> Vec<u8> {
        let mut p = vec![0u8; size.max(16)];
        p[..8].copy_from_slice(&i.to_le_bytes());
        p[8..16].copy_from_slice(&(!i).to_le_bytes());
        p
    }

    fn intact(p: &[u8]) -> bool {
        p.len() >= 16
            && id(p) == !u64::from_le_bytes(p[8..16].try_into().unwrap())
            && p[16..].iter().all(|b| *b == 0)
    }

    /// (receive time µs, bytes) of everything `rx` gets until it has been quiet for `quiet_ms`.
    async fn drain(rx: &impl Link, start: Instant, quiet_ms: u64) -> Vec<(u64, Vec<u8>)> {
        let mut out = Vec::new();
        let mut buf = vec![0u8; 2048];
        while let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(quiet_ms), rx.recv(&mut buf)).await
        {
            out.push((start.elapsed().as_micros() as u64, buf[..n].to_vec()));
        }
        out
    }

    /// Sends `n` packets of `size` bytes every `gap_us` through `tx` while `rx` collects them.
    async fn exchange(
        tx: &impl Link,
        rx: &impl Link,
        n: u64,
        gap_us: u64,
        size: usize,
    ) -> Vec<(u64, Vec<u8>)> {
        let start = Instant::now();
        let send = async {
            for i in 0..n {
                tx.send(&packet(i, size)).await.unwrap();
                tokio::time::sleep(Duration::from_micros(gap_us)).await;
            }
        };
        let (_, got) = tokio::join!(send, drain(rx, start, 2000));
        got
    }

    fn id(p: &[u8]) -> u64 {
        u64::from_le_bytes(p[..8].try_into().unwrap())
    }

    fn within(k: u64, n: u64, p: f64) -> bool {
        ((k as f64 / n as f64) - p).abs() < 4.0 * (p * (1.0 - p) / n as f64).sqrt()
    }

    #[tokio::test(start_paused = true)]
    async fn uplink_rates_latency_and_counters_over_a_memory_link() {
        let cfg = LinkImpairment {
            loss: 0.1,
            latency_ms: 40.0,
            jitter_ms: 4.0,
            reorder: 0.05,
            reorder_delay_ms: 25.0,
            duplicate: 0.02,
            corrupt: 0.03,
            ..Default::default()
        };
        let (near, far) = MemoryLink::pair();
        let link = ImpairedLink::new(near, cfg, LinkImpairment::default(), 11).unwrap();
        let n = 20_000u64;
        let got = exchange(&link, &far, n, 1000, 16).await;
        let c = link.counters();
        let up = c.channels.uplink;
        assert_eq!(up.offered, n);
        assert_eq!(up.delivered as usize, got.len());
        assert_eq!(up.delivered, n - up.lost + up.duplicated);
        assert_eq!(c.inner_send_errors, 0);
        assert_eq!(c.channels.downlink, Default::default());
        assert!(within(up.lost, n, 0.1), "{up:?}");
        assert!(within(up.reordered, n - up.lost, 0.05), "{up:?}");
        assert!(within(up.duplicated, n - up.lost, 0.02), "{up:?}");
        assert!(within(up.corrupted, n - up.lost, 0.03), "{up:?}");
        // Delivered ids: never one that was not sent intact except through a flipped bit.
        let intact: Vec<_> = got.iter().filter(|(_, p)| intact(p) && id(p) < n).collect();
        // Every corrupted copy is caught by the check (duplicates of a corrupted packet are corrupted too).
        let broken = got.len() - intact.len();
        assert!(broken >= up.corrupted as usize, "{broken} vs {up:?}");
        assert!(broken <= 2 * up.corrupted as usize, "{broken} vs {up:?}");
        // Latency: order kept under jitter, so the median one-way delay sits a little above 40 ms.
        let mut delays: Vec<f64> = intact
            .iter()
            .map(|(t, p)| (*t as f64 - id(p) as f64 * 1000.0) / 1e3)
            .collect();
        delays.sort_by(f64::total_cmp);
        let median_ms = delays[delays.len() / 2];
        assert!((40.0..48.0).contains(&median_ms), "median {median_ms} ms");
        assert!(delays[0] >= 40.0 - 4.0 * 4.0, "min {} ms", delays[0]);
        let inversions = intact
            .windows(2)
            .filter(|w| id(&w[1].1) < id(&w[0].1))
            .count();
        assert!(inversions > 200, "{inversions}");
    }

    #[tokio::test(start_paused = true)]
    async fn downlink_burst_loss_is_bursty_with_the_configured_mean() {
        let ge = GilbertElliott {
            p_good_to_bad: 0.01,
            p_bad_to_good: 0.1,
            loss_good: 0.0,
            loss_bad: 0.8,
        };
        let down = LinkImpairment {
            burst: Some(ge),
            ..Default::default()
        };
        let (near, far) = MemoryLink::pair();
        let link = ImpairedLink::new(near, LinkImpairment::default(), down, 5).unwrap();
        let n = 50_000u64;
        let got = exchange(&far, &link, n, 200, 12).await;
        let mut seen = vec![false; n as usize];
        for (_, p) in &got {
            seen[id(p) as usize] = true;
        }
        let losses = seen.iter().filter(|s| !**s).count() as f64;
        let rate = losses / n as f64;
        assert!(
            (rate - ge.mean_loss()).abs() < 0.02,
            "{rate} vs {}",
            ge.mean_loss()
        );
        let both = seen.windows(2).filter(|w| !w[0] && !w[1]).count() as f64;
        assert!(both / losses > 0.5, "conditional loss {}", both / losses);
        let d = link.counters().channels.downlink;
        assert_eq!(d.offered, n);
        assert_eq!(d.lost as f64, losses);
        assert_eq!(link.counters().channels.uplink, Default::default());
    }

    #[tokio::test(start_paused = true)]
    async fn bandwidth_cap_paces_to_the_configured_rate() {
        // A SiK radio's default air rate: 64 kbit/s; offered 200 kbit/s for 10 s.
        let cfg = LinkImpairment {
            bandwidth_bps: 64_000.0,
            bucket_bytes: 300.0,
            queue_limit_bytes: 1e9,
            ..Default::default()
        };
        let (near, far) = MemoryLink::pair();
        let link = ImpairedLink::symmetric(near, cfg, 3).unwrap();
        let got = exchange(&link, &far, 1000, 10_000, 250).await;
        assert_eq!(got.len(), 1000);
        let last_s = got.last().unwrap().0 as f64 / 1e6;
        let rate = 1000.0 * 250.0 * 8.0 / last_s;
        assert!((rate - 64_000.0).abs() / 64_000.0 < 0.05, "{rate} bit/s");
        // A bounded queue drops the excess instead.
        let (near, far) = MemoryLink::pair();
        let cfg = LinkImpairment {
            queue_limit_bytes: 4000.0,
            ..cfg
        };
        let link = ImpairedLink::symmetric(near, cfg, 3).unwrap();
        let got = exchange(&link, &far, 1000, 10_000, 250).await;
        let up = link.counters().channels.uplink;
        assert_eq!(up.queue_dropped + got.len() as u64, 1000);
        assert!(
            (got.len() as f64 / 1000.0 - 0.32).abs() < 0.03,
            "{}",
            got.len()
        );
    }

    async fn run_once(seed: u64) -> (Vec<(u64, Vec<u8>)>, ImpairedLinkCounters) {
        let cfg = LinkImpairment {
            loss: 0.2,
            latency_ms: 10.0,
            jitter_ms: 3.0,
            reorder: 0.1,
            duplicate: 0.05,
            corrupt: 0.05,
            bandwidth_bps: 100_000.0,
            ..Default::default()
        };
        let (near, far) = MemoryLink::pair();
        let link = ImpairedLink::symmetric(near, cfg, seed).unwrap();
        let got = exchange(&link, &far, 2000, 700, 40).await;
        (got, link.counters())
    }

    #[tokio::test(start_paused = true)]
    async fn same_seed_same_deliveries_other_seed_other_ones() {
        let a = run_once(21).await;
        let b = run_once(21).await;
        let c = run_once(22).await;
        assert_eq!(a, b);
        assert_ne!(a.0, c.0);
        assert!(a.1.channels.uplink.lost > 0);
    }

    #[tokio::test(start_paused = true)]
    async fn perfect_link_is_transparent_both_ways_and_a_closed_peer_is_an_error() {
        let (near, far) = MemoryLink::pair();
        let link = ImpairedLink::symmetric(near, LinkImpairment::default(), 1).unwrap();
        let up = exchange(&link, &far, 100, 100, 20).await;
        assert!(
            up.iter()
                .enumerate()
                .all(|(i, (_, p))| *p == packet(i as u64, 20))
        );
        let down = exchange(&far, &link, 100, 100, 20).await;
        assert!(
            down.iter()
                .enumerate()
                .all(|(i, (_, p))| *p == packet(i as u64, 20))
        );
        // The far end goes away: recv reports it (no hang, no panic), sends are counted as inner failures.
        drop(far);
        let mut buf = [0u8; 64];
        let err = tokio::time::timeout(Duration::from_secs(1), link.recv(&mut buf))
            .await
            .expect("recv returns")
            .unwrap_err();
        assert_eq!(err.kind(), io::ErrorKind::UnexpectedEof);
        link.send(b"anyone?").await.unwrap();
        tokio::time::sleep(Duration::from_millis(10)).await;
        assert_eq!(link.counters().inner_send_errors, 1);
    }

    #[test]
    fn needs_a_runtime_and_a_valid_configuration() {
        let (near, _far) = MemoryLink::pair();
        assert!(ImpairedLink::symmetric(near, LinkImpairment::default(), 1).is_err());
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        rt.block_on(async {
            let (near, _far) = MemoryLink::pair();
            let bad = LinkImpairment {
                loss: 1.5,
                ..Default::default()
            };
            let e = ImpairedLink::symmetric(near, bad, 1).err().unwrap();
            assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
        });
    }
}
