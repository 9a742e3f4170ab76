//! The router: every route, the layers around them, and the dashboard's files as the
//! fallback.
//!
//! From the outside in: the Host/Origin checks and the security headers ([`super::guard`]),
//! request tracing, the request counter, the body limit, then the route: `/ws`
//! ([`super::ws`]), `/api/*` and `/metrics` ([`super::rest`]), `/api/openapi.json`
//! ([`super::openapi`]), `/healthz`, and for any
//! other path the web directory's file, else the compiled-in one ([`super::assets`]), else
//! 404.

use super::state::AppState;
use super::{assets, guard, openapi, rest, ws};
use axum::Router;
use axum::extract::{DefaultBodyLimit, Request, State};
use axum::handler::HandlerWithoutStateExt;
use axum::middleware::{self, Next};
use axum::response::Response;
use axum::routing::{get, post};
use std::sync::atomic::Ordering;
use tower_http::services::ServeDir;
use tower_http::trace::TraceLayer;

/// The whole app: `/ws`, `/api/*`, `/metrics`, `/healthz`, static files as the fallback,
/// with request tracing, behind the Host/Origin checks and the security headers.
pub fn app(state: AppState) -> Router {
    let web = ServeDir::new(&state.options().web_dir).fallback(assets::builtin.into_service());
    Router::new()
        .route("/ws", get(ws::handler))
        .route("/api/config", get(rest::get_config).put(rest::put_config))
        .route("/api/config/keys", get(rest::get_config_keys))
        .route("/api/state", get(rest::get_state))
        .route("/api/drives", get(rest::get_drives))
        .route("/api/solve", post(rest::post_solve))
        .route("/api/feasibility", get(rest::get_feasibility))
        .route("/api/workspace", get(rest::get_workspace))
        .route("/api/recording", get(rest::get_recording).post(rest::post_recording))
        .route("/metrics", get(rest::get_metrics))
        .route("/api/openapi.json", get(openapi::get_openapi))
        .route("/healthz", get(rest::get_healthz))
        .fallback_service(web)
        .layer(DefaultBodyLimit::max(rest::MAX_BODY))
        .layer(middleware::from_fn_with_state(state.clone(), count_requests))
        .layer(TraceLayer::new_for_http())
        .with_state(state.clone())
        .layer(middleware::from_fn_with_state(state, guard::guard))
}

/// Counts every request (`http_requests_total`).
async fn count_requests(State(state): State<AppState>, req: Request, next: Next) -> Response {
    state.counters().http_requests.fetch_add(1, Ordering::Relaxed);
    next.run(req).await
}
