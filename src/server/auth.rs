//! The operator token, the back-off on wrong tokens, and the operator lease.
//!
//! The token comes from `TENDON_TELEOP_TOKEN` (at least [`MIN_TOKEN_CHARS`] characters) or
//! is generated at start (32 random hex characters, printed once on stderr); it is
//! compared in constant time, and never logged. [`Backoff`] limits how often one client
//! address may present a token. The lease says which WebSocket connection, if any, is the
//! one operator allowed to command.

use rand::Rng;
use std::collections::HashMap;
use std::net::IpAddr;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use subtle::ConstantTimeEq;
use tokio::sync::Notify;

/// Environment variable that sets the operator token.
pub const TOKEN_ENV: &str = "TENDON_TELEOP_TOKEN";
/// The environment variable holding the shape trackers' credential.
pub const SENSOR_TOKEN_ENV: &str = "TENDON_TELEOP_SENSOR_TOKEN";
/// Shortest token accepted from [`TOKEN_ENV`] \[characters\].
pub const MIN_TOKEN_CHARS: usize = 16;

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
    /// printed once on stderr so the operator can paste it into the dashboard. A set token
    /// shorter than [`MIN_TOKEN_CHARS`] is refused with one line saying so (not the token).
    pub fn from_env_or_generate() -> Result<Token, String> {
        match Token::from_env(TOKEN_ENV, "have one generated")? {
            Some(t) => Ok(t),
            None => {
                let t = Token::generate();
                eprintln!("operator token: {} (set {TOKEN_ENV} to choose one)", t.0);
                Ok(t)
            }
        }
    }

    /// The trackers' credential from `TENDON_TELEOP_SENSOR_TOKEN`, None when unset or
    /// blank (WebSocket sensors are then refused); one shorter than [`MIN_TOKEN_CHARS`], or
    /// equal to the operator's `operator` token, is refused with one line saying so.
    pub fn sensor_from_env(operator: &Token) -> Result<Option<Token>, String> {
        let t = Token::from_env(SENSOR_TOKEN_ENV, "refuse WebSocket sensors")?;
        if t.as_ref().is_some_and(|t| operator.matches(&t.0)) {
            return Err(format!(
                "{SENSOR_TOKEN_ENV} equals the operator token: a tracker needs a credential of its own"
            ));
        }
        Ok(t)
    }

    /// The token in environment variable `var`, trimmed; None when unset or blank. One
    /// shorter than [`MIN_TOKEN_CHARS`] is refused in one line (not the token) saying that
    /// unsetting it would `unset_does`.
    fn from_env(var: &str, unset_does: &str) -> Result<Option<Token>, String> {
        match std::env::var(var) {
            Ok(v) if !v.trim().is_empty() => {
                let n = v.trim().chars().count();
                if n < MIN_TOKEN_CHARS {
                    return Err(format!(
                        "{var} has {n} characters; it must have at least {MIN_TOKEN_CHARS} \
                         (use a long random token, or unset it to {unset_does})"
                    ));
                }
                Ok(Some(Token::new(v.trim())))
            }
            _ => Ok(None),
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

/// Wrong tokens one address may present at once before it is backed off.
pub const AUTH_BURST: f64 = 5.0;
/// Wrong tokens one address may present per second, on average, after the burst.
pub const AUTH_RATE_PER_S: f64 = 1.0;
/// Longest back-off [s]: the debt of wrong tokens is capped there.
const AUTH_MAX_BACKOFF_S: f64 = 60.0;
/// Addresses the back-off table remembers at most.
pub const BACKOFF_TABLE: usize = 4096;

/// The back-off on failed authentication, per client address: a token bucket of
/// [`AUTH_BURST`] refilled at [`AUTH_RATE_PER_S`], where each wrong token takes one and
/// may leave it in debt (so concurrent guesses pay for themselves, up to
/// `AUTH_MAX_BACKOFF_S` of waiting). While an address has less than one, its tokens are
/// not checked at all. IPv6 addresses count by their /64 (one host's usual share).
///
/// The table holds at most [`BACKOFF_TABLE`] addresses: when full, addresses whose bucket
/// has refilled are forgotten (they carry nothing), then the least backed-off eighth.
pub struct Backoff {
    table: Mutex<HashMap<IpAddr, (f64, Instant)>>,
    capacity: usize,
    burst: f64,
    rate: f64,
}

/// The table's key for an address: IPv4 (IPv4-mapped IPv6 too) as is, IPv6 by its /64.
fn key(addr: IpAddr) -> IpAddr {
    match addr {
        IpAddr::V4(_) => addr,
        IpAddr::V6(v6) => match v6.to_ipv4_mapped() {
            Some(v4) => IpAddr::V4(v4),
            None => IpAddr::V6((u128::from(v6) & !((1u128 << 64) - 1)).into()),
        },
    }
}

impl Backoff {
    /// A table of at most `capacity` addresses, each allowed `burst` wrong tokens at once
    /// and `rate` per second after that.
    pub fn new(capacity: usize, burst: f64, rate: f64) -> Backoff {
        Backoff {
            table: Mutex::new(HashMap::new()),
            capacity: capacity.max(1),
            burst: burst.max(1.0),
            rate: rate.max(1e-6),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<IpAddr, (f64, Instant)>> {
        self.table.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn level(&self, tokens: f64, since: Instant, now: Instant) -> f64 {
        (tokens + now.duration_since(since).as_secs_f64() * self.rate).min(self.burst)
    }

    /// `Ok` when `addr` may present a token now; else how long until it may.
    pub fn check(&self, addr: IpAddr) -> Result<(), Duration> {
        let now = Instant::now();
        match self.lock().get(&key(addr)) {
            Some(&(t, since)) => {
                let level = self.level(t, since, now);
                if level >= 1.0 { Ok(()) } else { Err(Duration::from_secs_f64((1.0 - level) / self.rate)) }
            }
            None => Ok(()),
        }
    }

    /// A wrong token from `addr`.
    pub fn fail(&self, addr: IpAddr) {
        let now = Instant::now();
        let k = key(addr);
        let mut t = self.lock();
        if !t.contains_key(&k) && t.len() >= self.capacity {
            let burst = self.burst;
            t.retain(|_, &mut (tokens, since)| self.level(tokens, since, now) < burst);
            if t.len() >= self.capacity {
                // Forget the least backed-off eighth at once, so that a flood of new
                // addresses costs one scan per eighth of the table, not one per address.
                let mut levels: Vec<(IpAddr, f64)> =
                    t.iter().map(|(a, &(tokens, since))| (*a, self.level(tokens, since, now))).collect();
                let n = (self.capacity / 8).max(1).min(levels.len());
                levels.select_nth_unstable_by(n - 1, |a, b| b.1.total_cmp(&a.1));
                for (a, _) in &levels[..n] {
                    t.remove(a);
                }
            }
        }
        let floor = 1.0 - AUTH_MAX_BACKOFF_S * self.rate;
        let e = t.entry(k).or_insert((self.burst, now));
        *e = ((self.level(e.0, e.1, now) - 1.0).max(floor), now);
    }

    /// Addresses remembered now.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// True when no address is remembered.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The lease holder's id while ROS 2 holds it (connection ids count up from 1).
pub const ROS2_HOLDER: u64 = u64::MAX;

/// Who holds the operator lease: telemetry's `lease`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Holder {
    /// Nobody: commands move nothing.
    Nobody,
    /// An operator on the WebSocket.
    Console,
    /// The ROS 2 node's command topics.
    Ros2,
}

impl Holder {
    /// `null`, `"console"` or `"ros2"`.
    pub fn name(self) -> Option<&'static str> {
        match self {
            Holder::Nobody => None,
            Holder::Console => Some("console"),
            Holder::Ros2 => Some("ros2"),
        }
    }
}

/// The holder of the operator lease: a connection id and how to tell it that it lost the lease.
struct HeldBy {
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
    holder: Mutex<Option<HeldBy>>,
}

impl Lease {
    fn lock(&self) -> std::sync::MutexGuard<'_, Option<HeldBy>> {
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
                *g = Some(HeldBy { conn, lost: lost.clone() });
                Acquire::TookOver
            }
            None => {
                *g = Some(HeldBy { conn, lost: lost.clone() });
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

    /// Pass the lease from `from` to `to` (notified as `lost` if it is later taken over);
    /// false, and nothing changes, when `from` does not hold it.
    pub fn hand_over(&self, from: u64, to: u64, lost: Arc<Notify>) -> bool {
        let mut g = self.lock();
        if g.as_ref().is_some_and(|h| h.conn == from) {
            *g = Some(HeldBy { conn: to, lost });
            true
        } else {
            false
        }
    }

    /// Who holds the lease: nobody, a console's connection or ROS 2.
    pub fn holder_kind(&self) -> Holder {
        match self.holder() {
            None => Holder::Nobody,
            Some(ROS2_HOLDER) => Holder::Ros2,
            Some(_) => Holder::Console,
        }
    }

    /// True when some connection holds the lease.
    pub fn is_held(&self) -> bool {
        self.lock().is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v4(i: u32) -> IpAddr {
        IpAddr::V4(std::net::Ipv4Addr::from(0x0a00_0000 + i))
    }

    /// The burst, then nothing until the bucket refills; other addresses are not affected.
    #[test]
    fn backoff_allows_the_burst_then_the_rate() {
        let b = Backoff::new(16, 3.0, 10.0);
        for _ in 0..3 {
            assert!(b.check(v4(1)).is_ok());
            b.fail(v4(1));
        }
        let wait = b.check(v4(1)).unwrap_err();
        assert!(wait > Duration::from_millis(50) && wait <= Duration::from_millis(100), "{wait:?}");
        assert!(b.check(v4(2)).is_ok());
        std::thread::sleep(Duration::from_millis(120));
        assert!(b.check(v4(1)).is_ok());
        // Debt: concurrent failures (checked before any failed) push the wait further out.
        for _ in 0..5 {
            b.fail(v4(1));
        }
        assert!(b.check(v4(1)).unwrap_err() > Duration::from_millis(400));
    }

    /// 20 000 distinct addresses: the table stays at its capacity, and a backed-off
    /// address among them is not the one forgotten.
    #[test]
    fn backoff_table_is_bounded() {
        let b = Backoff::new(1000, 2.0, 0.001);
        for _ in 0..3 {
            b.fail(v4(0));
        }
        for i in 1..20_000 {
            b.fail(v4(i));
            assert!(b.len() <= 1000);
        }
        assert!(b.check(v4(0)).is_err(), "the most backed-off address is kept");
        // IPv6 by /64: one host's addresses share a bucket.
        let a: IpAddr = "2001:db8::1".parse().unwrap();
        let c: IpAddr = "2001:db8::ffff:1".parse().unwrap();
        let b = Backoff::new(10, 1.0, 0.001);
        b.fail(a);
        assert!(b.check(c).is_err());
        assert!(b.check("2001:db8:0:1::1".parse().unwrap()).is_ok());
    }
}
