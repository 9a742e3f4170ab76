//! The operator's requests to the control thread ([`Request`]: stop, reset, clutch,
//! shutdown) and how they are posted ([`Posted`]).

/// A request to the control thread. Requests are applied in the order they were posted
/// (a bounded queue, not a set of bits: a clutch bounced out, in and out ends out), and each
/// in its place among the operator's commands: one posted after a command applies after it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Request {
    /// Quick stop: hold where the targets are; commands sent before it are dropped.
    Stop,
    /// Clear a fault: fault reset, re-enable, then hold.
    Reset,
    /// Shut down: hold, disable the drives, end the thread.
    Shutdown,
    /// The operator's clutch out: tip deltas move nothing, the target follows the tip.
    ClutchOut,
    /// The operator's clutch in again: deltas move the target from where the tip is.
    ClutchIn,
}

impl Request {
    /// Every request, in the order of `Request::bit`.
    pub const ALL: [Request; 5] =
        [Request::Stop, Request::Reset, Request::Shutdown, Request::ClutchOut, Request::ClutchIn];

    /// The name on the wire and in a recording's `/event` channel.
    pub fn name(self) -> &'static str {
        match self {
            Request::Stop => "stop",
            Request::Reset => "reset",
            Request::Shutdown => "shutdown",
            Request::ClutchOut => "clutch_out",
            Request::ClutchIn => "clutch_in",
        }
    }

    /// The request of this name.
    pub fn from_name(name: &str) -> Option<Request> {
        Request::ALL.into_iter().find(|r| r.name() == name)
    }

    /// True for the requests that only ever make the catheter move less (stop, shutdown,
    /// clutch out): when the queue is full they are kept anyway (see [`super::Link::request`]).
    pub fn is_safe(self) -> bool {
        matches!(self, Request::Stop | Request::Shutdown | Request::ClutchOut)
    }

    pub(super) fn bit(self) -> u32 {
        1 << self as u32
    }
}

/// A request as posted: what, and the command slot's version at the time (the commands
/// up to that version were posted before it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Posted {
    /// The request.
    pub request: Request,
    /// [`crate::sync::SeqLock::version`] of the command slot when it was posted.
    pub after_version: u64,
}

/// Requests the queue holds between two cycles; a cycle takes them all.
pub const REQUEST_QUEUE: usize = 64;
