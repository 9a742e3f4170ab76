//! The operator token and the operator lease.
//!
//! The token comes from `TENDON_TELEOP_TOKEN` or is generated at start (32 random hex
//! characters, printed once on stderr); it is compared in constant time. The lease says
//! which WebSocket connection, if any, is the one operator allowed to command.

use rand::Rng;
use std::sync::{Arc, Mutex};
use subtle::ConstantTimeEq;
use tokio::sync::Notify;

/// Environment variable that sets the operator token.
pub const TOKEN_ENV: &str = "TENDON_TELEOP_TOKEN";

/// The operator token, compared in constant time.
#[derive(Clone)]
pub struct Token(Arc<str>);

impl std::fmt::Debug for Token {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Token(..)")
    }
}

impl Token {
    /// A token with this value.
    pub fn new(value: impl Into<String>) -> Token {
        Token(Arc::from(value.into()))
    }

    /// 32 random hex characters (128 bits).
    pub fn generate() -> Token {
        let bytes: [u8; 16] = rand::rng().random();
        Token::new(bytes.iter().map(|b| format!("{b:02x}")).collect::<String>())
    }

    /// The token from `TENDON_TELEOP_TOKEN` when set and not blank, else a generated one,
    /// printed once on stderr so the operator can paste it into the dashboard.
    pub fn from_env_or_generate() -> Token {
        match std::env::var(TOKEN_ENV) {
            Ok(v) if !v.trim().is_empty() => {
                if v.trim().len() < 16 {
                    tracing::warn!("{TOKEN_ENV} is shorter than 16 characters; use a long random token");
                }
                Token::new(v.trim())
            }
            _ => {
                let t = Token::generate();
                eprintln!("operator token: {} (set {TOKEN_ENV} to choose one)", t.0);
                t
            }
        }
    }

    /// The token's value (for the command line that generated it).
    pub fn expose(&self) -> &str {
        &self.0
    }

    /// Constant-time comparison (the length of a wrong guess may leak, its content does not).
    pub fn matches(&self, candidate: &str) -> bool {
        bool::from(self.0.as_bytes().ct_eq(candidate.as_bytes()))
    }

    /// Check an `Authorization: Bearer <token>` header value.
    pub fn matches_bearer(&self, header: Option<&str>) -> bool {
        match header.and_then(|h| h.strip_prefix("Bearer ")) {
            Some(t) => self.matches(t.trim()),
            None => false,
        }
    }
}

/// The holder of the operator lease: a connection id and how to tell it that it lost the lease.
struct Holder {
    conn: u64,
    lost: Arc<Notify>,
}

/// The outcome of asking for the lease.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Acquire {
    /// The lease was free, or already this connection's.
    Granted,
    /// Another connection held it and was displaced (`take_over`).
    TookOver,
    /// Another connection holds it.
    Held,
}

/// One operator at a time.
#[derive(Default)]
pub struct Lease {
    holder: Mutex<Option<Holder>>,
}

impl Lease {
    fn lock(&self) -> std::sync::MutexGuard<'_, Option<Holder>> {
        self.holder.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Ask for the lease for connection `conn`; `lost` is notified if it is later taken over.
    pub fn acquire(&self, conn: u64, lost: &Arc<Notify>, take_over: bool) -> Acquire {
        let mut g = self.lock();
        match g.as_ref() {
            Some(h) if h.conn == conn => Acquire::Granted,
            Some(_) if !take_over => Acquire::Held,
            Some(h) => {
                h.lost.notify_one();
                *g = Some(Holder { conn, lost: lost.clone() });
                Acquire::TookOver
            }
            None => {
                *g = Some(Holder { conn, lost: lost.clone() });
                Acquire::Granted
            }
        }
    }

    /// True when `conn` holds the lease.
    pub fn is_holder(&self, conn: u64) -> bool {
        self.lock().as_ref().is_some_and(|h| h.conn == conn)
    }

    /// The connection holding the lease, if any.
    pub fn holder(&self) -> Option<u64> {
        self.lock().as_ref().map(|h| h.conn)
    }

    /// Release the lease if `conn` holds it; true when it did.
    pub fn release(&self, conn: u64) -> bool {
        let mut g = self.lock();
        if g.as_ref().is_some_and(|h| h.conn == conn) {
            *g = None;
            true
        } else {
            false
        }
    }

    /// True when some connection holds the lease.
    pub fn is_held(&self) -> bool {
        self.lock().is_some()
    }
}
