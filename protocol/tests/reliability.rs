//! The reliability state machine over a seeded, fault-injecting simulated link: loss up to
//! 50 %, reordering, duplication, a 30 s outage, restarts of either end.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};

use proptest::prelude::*;
use sagscope_protocol::envelope;
use sagscope_protocol::fragment::Datagram;
use sagscope_protocol::packets::Packet;
use sagscope_protocol::reliability::{Receiver, ReceiverConfig, Sender, SenderConfig};

/// splitmix64: a tiny deterministic generator so the tests need no RNG crate.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }
}

/// One direction of the simulated radio.
struct Channel {
    in_flight: BinaryHeap<Reverse<(u64, u64, Vec<u8>)>>,
    counter: u64,
    loss: f64,
    duplicate: f64,
    outage_us: (u64, u64),
}

impl Channel {
    fn new(loss: f64, outage_us: (u64, u64)) -> Self {
        Self {
            in_flight: BinaryHeap::new(),
            counter: 0,
            loss,
            duplicate: 0.05,
            outage_us,
        }
    }

    fn send(&mut self, rng: &mut Rng, datagram: &Datagram, now_us: u64) {
        if (self.outage_us.0..self.outage_us.1).contains(&now_us) || rng.unit() < self.loss {
            return;
        }
        let copies = if rng.unit() < self.duplicate { 2 } else { 1 };
        for _ in 0..copies {
            // 40..160 ms latency: datagrams overtake each other.
            let arrival = now_us + 40_000 + rng.below(120_000);
            self.counter += 1;
            self.in_flight
                .push(Reverse((arrival, self.counter, datagram.to_vec())));
        }
    }

    fn due(&mut self, now_us: u64) -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        while self
            .in_flight
            .peek()
            .is_some_and(|Reverse((t, _, _))| *t <= now_us)
        {
            if let Some(Reverse((_, _, bytes))) = self.in_flight.pop() {
                out.push(bytes);
            }
        }
        out
    }
}

fn message(index: u32) -> Vec<u8> {
    // Alternate one-fragment keyframe-sized messages with three-fragment ones.
    let len = if index.is_multiple_of(3) { 300 } else { 90 };
    (0..len).map(|i| (index as usize * 31 + i) as u8).collect()
}

struct Outcome {
    delivered: BTreeMap<Vec<u8>, u32>,
    evicted: Vec<Vec<u8>>,
    sender_idle: bool,
}

const TICK_US: u64 = 10_000;

/// Push `messages` at 2 per second, run until the sender is idle or `limit_us` has passed.
fn simulate<const N: usize>(
    seed: u64,
    loss: f64,
    outage_us: (u64, u64),
    messages: u32,
    limit_us: u64,
) -> Outcome {
    let mut rng = Rng(seed);
    let mut sender: Sender<N> = Sender::new(7, SenderConfig::default());
    let mut receiver: Receiver = Receiver::new(ReceiverConfig::default());
    let mut up = Channel::new(loss, outage_us);
    let mut down = Channel::new(loss, outage_us);
    let mut outcome = Outcome {
        delivered: BTreeMap::new(),
        evicted: Vec::new(),
        sender_idle: false,
    };
    let mut pushed = 0;
    let mut now = 0;
    while now < limit_us {
        if pushed < messages && now >= u64::from(pushed) * 500_000 {
            let pushed_now = sender.push(&message(pushed)).unwrap();
            if let Some(evicted) = pushed_now.evicted {
                outcome.evicted.push(evicted.bytes.to_vec());
            }
            pushed += 1;
        }
        // Radio budget: 4 datagrams per 10 ms tick (~41 kB/s).
        for _ in 0..4 {
            match sender.poll_transmit(now) {
                Some(datagram) => up.send(&mut rng, &datagram, now),
                None => break,
            }
        }
        for datagram in up.due(now) {
            if let Some(delivery) = receiver.handle_datagram(&datagram, now).unwrap()
                && delivery.key.reliable
            {
                *outcome
                    .delivered
                    .entry(delivery.bytes.to_vec())
                    .or_default() += 1;
            }
        }
        while let Some(feedback) = receiver.poll_feedback(now) {
            down.send(&mut rng, &feedback, now);
        }
        for datagram in down.due(now) {
            sender.handle_feedback(&datagram, now).unwrap();
        }
        if pushed == messages && sender.in_flight() == 0 {
            outcome.sender_idle = true;
            break;
        }
        now += TICK_US;
    }
    outcome
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 12, .. ProptestConfig::default() })]

    #[test]
    fn exactly_once_under_loss_and_a_30_s_outage(seed in any::<u64>(), loss in 0.0f64..=0.5) {
        let messages = 120;
        let outcome = simulate::<256>(seed, loss, (20_000_000, 50_000_000), messages, 900_000_000);
        prop_assert!(outcome.sender_idle, "sender still holds messages at the time limit");
        prop_assert!(outcome.evicted.is_empty());
        prop_assert_eq!(outcome.delivered.len(), messages as usize);
        for index in 0..messages {
            prop_assert_eq!(outcome.delivered.get(&message(index)).copied(), Some(1), "message {}", index);
        }
    }

    #[test]
    fn a_small_queue_hands_back_what_it_cannot_hold(seed in any::<u64>(), loss in 0.0f64..=0.5) {
        let messages = 80;
        let outcome = simulate::<8>(seed, loss, (5_000_000, 35_000_000), messages, 900_000_000);
        prop_assert!(outcome.sender_idle);
        prop_assert!(!outcome.evicted.is_empty(), "a 30 s outage must overflow 8 slots");
        for index in 0..messages {
            let bytes = message(index);
            let delivered = outcome.delivered.get(&bytes).copied().unwrap_or(0);
            prop_assert!(delivered <= 1, "message {} delivered {} times", index, delivered);
            prop_assert!(delivered == 1 || outcome.evicted.contains(&bytes), "message {} lost", index);
        }
    }
}

#[test]
fn the_full_loss_table_converges() {
    // Snapshot-style table over loss × seed: every cell must deliver all messages exactly once.
    for loss in [0.0, 0.1, 0.3, 0.5] {
        for seed in 0..3 {
            let outcome = simulate::<256>(seed, loss, (10_000_000, 40_000_000), 60, 900_000_000);
            assert!(outcome.sender_idle, "loss {loss} seed {seed}");
            assert_eq!(outcome.delivered.len(), 60, "loss {loss} seed {seed}");
            assert!(outcome.delivered.values().all(|&n| n == 1));
        }
    }
}

fn deliver_all<const N: usize>(
    sender: &mut Sender<N>,
    receiver: &mut Receiver,
    start_us: u64,
    got: &mut Vec<Vec<u8>>,
) -> u64 {
    let mut now = start_us;
    for _ in 0..2000 {
        while let Some(datagram) = sender.poll_transmit(now) {
            if let Some(delivery) = receiver.handle_datagram(&datagram, now).unwrap()
                && delivery.key.reliable
            {
                got.push(delivery.bytes.to_vec());
            }
        }
        while let Some(feedback) = receiver.poll_feedback(now) {
            sender.handle_feedback(&feedback, now).unwrap();
        }
        if sender.in_flight() == 0 {
            break;
        }
        now += TICK_US;
    }
    now
}

#[test]
fn a_restarted_sender_starts_a_new_epoch() {
    let mut receiver: Receiver = Receiver::new(ReceiverConfig::default());
    let mut first: Sender<16> = Sender::new(1, SenderConfig::default());
    let mut got = Vec::new();
    for index in 0..5 {
        first.push(&message(index)).unwrap();
    }
    // Capture a late reliable datagram of the first epoch (the first datagram is its Sync).
    let _sync = first.poll_transmit(0).unwrap();
    let late = first.poll_transmit(0).unwrap();
    assert_eq!(late[0], 1, "reliable");
    let now = deliver_all(&mut first, &mut receiver, 0, &mut got);
    assert_eq!(got.len(), 5);
    // Restart: same sequence numbers again, new epoch; nothing is mistaken for a duplicate.
    let mut second: Sender<16> = Sender::new(2, SenderConfig::default());
    for index in 10..15 {
        second.push(&message(index)).unwrap();
    }
    deliver_all(&mut second, &mut receiver, now, &mut got);
    assert_eq!(got.len(), 10);
    assert_eq!(receiver.epoch(), Some(2));
    assert_eq!(receiver.stats().epoch_changes, 1);
    // A late datagram of the retired epoch neither delivers nor resets.
    assert!(receiver.handle_datagram(&late, now + 1).unwrap().is_none());
    assert_eq!(receiver.epoch(), Some(2));
    assert!(receiver.stats().stale_epoch >= 1);
}

#[test]
fn a_restarted_receiver_resynchronises_from_sync() {
    let mut sender: Sender<64> = Sender::new(3, SenderConfig::default());
    let mut receiver: Receiver = Receiver::new(ReceiverConfig::default());
    let mut got = Vec::new();
    for index in 0..40 {
        sender.push(&message(index)).unwrap();
    }
    let now = deliver_all(&mut sender, &mut receiver, 0, &mut got);
    assert_eq!(got.len(), 40);
    // The ground restarts (fresh receiver) while new messages are in flight.
    for index in 40..50 {
        sender.push(&message(index)).unwrap();
    }
    let mut fresh: Receiver = Receiver::new(ReceiverConfig::default());
    let mut after = Vec::new();
    deliver_all(&mut sender, &mut fresh, now + 2_000_000, &mut after);
    assert_eq!(after.len(), 10);
    assert_eq!(sender.in_flight(), 0);
    assert_eq!(fresh.next_expected(), 50);
    assert!(fresh.stats().syncs >= 1);
}

#[test]
fn feedback_names_exactly_the_gaps() {
    let mut sender: Sender<16> = Sender::new(9, SenderConfig::default());
    let mut receiver: Receiver = Receiver::new(ReceiverConfig::default());
    for index in 0..6 {
        sender.push(&message(index + 1)).unwrap(); // one-fragment messages except index 2
    }
    let mut datagrams = Vec::new();
    while let Some(datagram) = sender.poll_transmit(0) {
        datagrams.push(datagram);
    }
    // datagrams[0] is the Sync; then seq 0, 1, 2 (3 fragments), 3, 4, 5. Drop seq 1 and seq 4.
    let mut kept = 0;
    for datagram in &datagrams {
        let seq = u32::from_le_bytes([datagram[3], datagram[4], datagram[5], datagram[6]]);
        if datagram[0] == 1 && (seq == 1 || seq == 4) {
            continue;
        }
        if receiver.handle_datagram(datagram, 1000).unwrap().is_some() {
            kept += 1;
        }
    }
    assert_eq!(kept, 4);
    let ack = receiver.poll_feedback(2000).unwrap();
    let Packet::Ack(ack) = envelope::decode(&ack[8..]).unwrap() else {
        panic!("expected an Ack")
    };
    assert_eq!(ack.next_expected, 1);
    assert_eq!(
        ack.received
            .iter()
            .map(|r| (r.first, r.last))
            .collect::<Vec<_>>(),
        [(2, 3), (5, 5)]
    );
    let nack = receiver.poll_feedback(2000).unwrap();
    let Packet::Nack(nack) = envelope::decode(&nack[8..]).unwrap() else {
        panic!("expected a Nack")
    };
    assert_eq!(
        nack.missing
            .iter()
            .map(|r| (r.first, r.last))
            .collect::<Vec<_>>(),
        [(1, 1), (4, 4)]
    );
    // Applying them leaves exactly the two missing messages in flight, resent after the holdoff.
    sender.handle_ack(&ack);
    assert_eq!(sender.in_flight(), 2);
    sender.handle_nack(&nack, 1_000_000);
    let mut resent = Vec::new();
    while let Some(datagram) = sender.poll_transmit(1_000_000) {
        if datagram[0] == 1 {
            resent.push(u32::from_le_bytes([
                datagram[3],
                datagram[4],
                datagram[5],
                datagram[6],
            ]));
        }
    }
    assert_eq!(resent, [1, 4]);
}

#[test]
fn overflow_hands_back_the_oldest() {
    let mut sender: Sender<2> = Sender::new(1, SenderConfig::default());
    assert!(sender.push(b"a").unwrap().evicted.is_none());
    assert!(sender.push(b"b").unwrap().evicted.is_none());
    let pushed = sender.push(b"c").unwrap();
    let evicted = pushed.evicted.unwrap();
    assert_eq!((evicted.seq, evicted.bytes.as_slice()), (0, &b"a"[..]));
    assert_eq!(pushed.seq, 2);
    assert_eq!(sender.oldest_unacked(), 1);
    assert_eq!(sender.stats().evicted, 1);
    assert!(sender.push(&[]).is_err());
    assert!(sender.push(&[0; envelope::MAX_PACKET_LEN + 1]).is_err());
}
