//! What every request passes before its handler, and what every response carries.
//!
//! - `Host` must name this server: the bound address, a host of `allowed_origins`, or on a
//!   loopback (or unspecified) bind `localhost` and the loopback addresses; the port is not
//!   compared (a port forward may change it; DNS rebinding needs a foreign *name*). A
//!   foreign or missing `Host` gets 403/400, so a page of another site whose name was made
//!   to resolve to this address cannot read `/api/*` or `/metrics`.
//! - More than one `Origin` header gets 400 (only one could be checked).
//! - A request with `Authorization` from an address backed off for wrong tokens
//!   ([`super::auth::Backoff`]) gets 429 with `Retry-After`, its token unchecked; a 401
//!   from the handler counts as a wrong token for the address.
//! - Every response carries `Content-Security-Policy` ([`CSP`]), `X-Content-Type-Options:
//!   nosniff` and `X-Frame-Options: DENY`.

use super::conn::Peer;
use super::error::ApiError;
use super::state::AppState;
use axum::extract::{Request, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use std::net::{IpAddr, SocketAddr};
use std::sync::atomic::Ordering;

/// The dashboard's Content-Security-Policy: nothing but its own scripts, styles, images
/// (and the inline `data:` favicon) and its own WebSocket; no forms, no `<base>`, and
/// never inside a frame. The browser test runs the page under it.
pub const CSP: &str = "default-src 'none'; script-src 'self'; style-src 'self'; img-src 'self' data:; \
                       connect-src 'self'; form-action 'none'; base-uri 'none'; frame-ancestors 'none'";

/// The middleware: the checks above, the handler, the headers.
pub(super) async fn guard(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let peer = req.extensions().get::<Peer>().map(|p| p.addr);
    let mut resp = match check_headers(&state, req.headers(), req.uri()) {
        Err(refusal) => {
            state.counters().http_refused.fetch_add(1, Ordering::Relaxed);
            if let Some(n) = state.inner.logs.refused.hit() {
                let from = peer.map(|p| p.ip().to_string()).unwrap_or_default();
                tracing::warn!("request from {from} refused: {}{}", refusal.1, super::metrics::more(n));
            }
            refusal.0.into_response()
        }
        Ok(()) => with_backoff(&state, peer, req, next).await,
    };
    let h = resp.headers_mut();
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    resp
}

/// The Bearer back-off around the handler.
async fn with_backoff(state: &AppState, peer: Option<SocketAddr>, req: Request, next: Next) -> Response {
    let bearer = req.headers().contains_key(header::AUTHORIZATION);
    let ip = peer.map(|p| p.ip());
    if let (true, Some(ip)) = (bearer, ip) {
        if let Err(wait) = state.inner.backoff.check(ip) {
            state.counters().auth_backed_off.fetch_add(1, Ordering::Relaxed);
            if let Some(n) = state.inner.logs.backed_off.hit() {
                tracing::warn!("token from {ip} refused unchecked: backed off{}", super::metrics::more(n));
            }
            let retry_after_s = wait.as_secs_f64().ceil().max(1.0) as u64;
            return ApiError::BackedOff { retry_after_s }.into_response();
        }
    }
    let resp = next.run(req).await;
    if bearer && resp.status() == StatusCode::UNAUTHORIZED {
        state.counters().auth_failures.fetch_add(1, Ordering::Relaxed);
        if let Some(ip) = ip {
            state.inner.backoff.fail(ip);
        }
        if let Some(n) = state.inner.logs.auth_failed.hit() {
            let from = ip.map(|i| i.to_string()).unwrap_or_default();
            tracing::warn!("wrong Bearer token from {from}{}", super::metrics::more(n));
        }
    }
    resp
}

/// A refusal: the response, and what to log.
type Refusal = (ApiError, &'static str);

fn check_headers(state: &AppState, headers: &HeaderMap, uri: &axum::http::Uri) -> Result<(), Refusal> {
    if headers.get_all(header::ORIGIN).iter().nth(1).is_some() {
        return Err((ApiError::BadRequest("more than one Origin header".into()), "repeated Origin"));
    }
    let mut hosts = headers.get_all(header::HOST).iter();
    let host = match (hosts.next(), hosts.next()) {
        (Some(h), None) => h.to_str().ok(),
        (None, _) => None,
        (Some(_), Some(_)) => {
            return Err((ApiError::BadRequest("more than one Host header".into()), "repeated Host"));
        }
    };
    let Some(host) = host else {
        return Err((ApiError::BadRequest("missing Host header".into()), "no Host"));
    };
    let local = state.local_addr();
    let cfg = state.config();
    let ok = host_allowed(host, local, &cfg.server.allowed_origins)
        && uri.authority().is_none_or(|a| host_allowed(a.as_str(), local, &cfg.server.allowed_origins));
    if ok { Ok(()) } else { Err((ApiError::Forbidden("Host is not this server".into()), "foreign Host")) }
}

/// The host part of `host[:port]` or `[v6]:port`, lower-cased, without brackets.
fn host_name(authority: &str) -> String {
    let a = authority.trim();
    let a = a.rsplit_once('@').map_or(a, |(_, h)| h);
    let h = if let Some(rest) = a.strip_prefix('[') {
        rest.split_once(']').map_or(rest, |(h, _)| h)
    } else {
        a.rsplit_once(':').filter(|(_, p)| p.chars().all(|c| c.is_ascii_digit())).map_or(a, |(h, _)| h)
    };
    h.trim_end_matches('.').to_ascii_lowercase()
}

/// Does `host` (a Host header or an absolute URI's authority) name this server?
pub(super) fn host_allowed(host: &str, local: Option<SocketAddr>, allowed_origins: &[String]) -> bool {
    let name = host_name(host);
    if name.is_empty() {
        return false;
    }
    let bind = local.map(|l| l.ip());
    let loopback_or_any = bind.is_none_or(|b| b.is_loopback() || b.is_unspecified());
    if let Ok(ip) = name.parse::<IpAddr>() {
        let same = bind.is_some_and(|b| b == ip || b.is_unspecified());
        if same || (loopback_or_any && ip.is_loopback()) {
            return true;
        }
    } else if loopback_or_any && name == "localhost" {
        return true;
    }
    allowed_origins.iter().any(|o| {
        let authority = o.split_once("://").map_or(o.as_str(), |(_, rest)| rest);
        let authority = authority.split('/').next().unwrap_or("");
        !authority.is_empty() && host_name(authority) == name
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_names() {
        assert_eq!(host_name("127.0.0.1:8080"), "127.0.0.1");
        assert_eq!(host_name("[::1]:8080"), "::1");
        assert_eq!(host_name("LocalHost"), "localhost");
        assert_eq!(host_name("console.example.:443"), "console.example");
    }

    #[test]
    fn hosts_of_this_server_only() {
        let lo: SocketAddr = "127.0.0.1:8080".parse().unwrap();
        let origins = vec!["http://127.0.0.1:8080".to_string(), "https://console.example".to_string()];
        for h in ["127.0.0.1:8080", "127.0.0.1", "localhost:8080", "[::1]:8080", "console.example:9000"] {
            assert!(host_allowed(h, Some(lo), &origins), "{h}");
        }
        for h in ["evil.example:8080", "localhost.evil.example", "10.0.0.1:8080", "", ":8080", "127.0.0.1.evil"] {
            assert!(!host_allowed(h, Some(lo), &origins), "{h}");
        }
        let lan: SocketAddr = "192.168.1.5:8080".parse().unwrap();
        assert!(host_allowed("192.168.1.5:8080", Some(lan), &origins));
        assert!(!host_allowed("localhost:8080", Some(lan), &origins));
        assert!(!host_allowed("127.0.0.1:8080", Some(lan), &[]));
        let any: SocketAddr = "0.0.0.0:8080".parse().unwrap();
        assert!(host_allowed("10.1.2.3:8080", Some(any), &[]));
        assert!(!host_allowed("rebind.evil.example:8080", Some(any), &[]));
    }
}
