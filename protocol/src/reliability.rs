//! Sans-IO selective-repeat reliability over lossy datagrams.
//!
//! - [`Sender`] (air): assigns sequence numbers to encoded packets, keeps them in a bounded
//!   queue until acknowledged, hands out datagrams to transmit ([`Sender::poll_transmit`]),
//!   retransmits on [`crate::packets::Nack`] or after a timeout (with exponential back-off), and
//!   announces its window with periodic [`crate::packets::Sync`] packets. When the queue is full,
//!   the **oldest** unacknowledged message is handed back to the caller ([`Evicted`]) so the
//!   firmware can spool it; nothing is dropped silently.
//! - [`Receiver`] (ground): reassembles fragments, delivers every reliable message exactly once
//!   (out of order as it arrives), and produces [`crate::packets::Ack`] /
//!   [`crate::packets::Nack`] feedback datagrams ([`Receiver::poll_feedback`]).
//!
//! Time is passed in as microseconds on every call (any monotonic clock); there are no
//! threads, timers or allocation. The caller decides when to call `poll_*` (e.g. every
//! 10 ms, or as its radio's bandwidth allows).
//!
//! Epochs: a sender picks a new `epoch` each time it starts (the firmware keeps a counter in
//! its spool directory). A receiver that sees a new epoch starts a fresh sequence space and
//! ignores late datagrams of the epochs it retired. After a restart of the receiver itself,
//! or when the sender handed messages back to its spool, the sender's `Sync` tells the receiver
//! which sequence numbers it can stop waiting for.
//!
//! Exactly-once holds per epoch. Messages re-sent from the spool after an eviction or a
//! restart get new sequence numbers, so the application de-duplicates those by content
//! (the ground keys keyframes by session and `frame_seq`).

mod receiver;
mod sender;

pub use receiver::{Delivery, ReceiveError, Receiver, ReceiverConfig, ReceiverStats};
pub use sender::{Evicted, FeedbackError, PushError, Pushed, Sender, SenderConfig, SenderStats};

/// Span of sequence numbers the receiver tracks above its cumulative point; the sender never has
/// more than this many sequence numbers in flight past its oldest unacknowledged one.
pub const RECEIVE_WINDOW: u32 = 1024;
