//! The REST API as an OpenAPI 3 document, generated from the handlers' `#[utoipa::path]`
//! annotations (the server's `rest` and `ws` modules), its bodies' schemas from the wire
//! types ([`super::schemas`]), and served at `GET /api/openapi.json` (and committed as
//! `docs/schema/openapi.json`). `tests/server/rest.rs` checks that it lists every route of
//! the router.

use super::{rest, ws};
use axum::response::{IntoResponse, Response};
use utoipa::openapi::security::{Http, HttpAuthScheme, SecurityScheme};
use utoipa::{Modify, OpenApi};

#[derive(OpenApi)]
#[openapi(
    info(
        title = "tendon-teleop",
        description = "The REST API of the tendon-teleop server. The WebSocket at /ws carries the operator's \
                       commands and the telemetry; its messages are in the book's API chapter."
    ),
    paths(
        rest::get_config,
        rest::put_config,
        rest::get_config_keys,
        rest::get_state,
        rest::get_drives,
        rest::post_solve,
        rest::get_feasibility,
        rest::get_workspace,
        rest::get_recording,
        rest::post_recording,
        rest::get_metrics,
        rest::get_healthz,
        ws::handler,
        get_openapi,
    ),
    modifiers(&Bearer),
    tags(
        (name = "configuration", description = "The running configuration and its keys"),
        (name = "control", description = "The controller's state and dry-run solves"),
        (name = "model", description = "The design's feasible region and workspace"),
        (name = "recording", description = "MCAP recordings on the server"),
        (name = "operations", description = "Health, metrics, this document"),
        (name = "websocket", description = "The operator's and observers' WebSocket"),
    )
)]
struct ApiDoc;

/// The Bearer scheme of the operator token (`Authorization: Bearer TOKEN`).
struct Bearer;

impl Modify for Bearer {
    fn modify(&self, doc: &mut utoipa::openapi::OpenApi) {
        let components = doc.components.get_or_insert_with(Default::default);
        components.add_security_scheme("bearer", SecurityScheme::Http(Http::new(HttpAuthScheme::Bearer)));
    }
}

/// The document, as JSON.
pub fn document() -> serde_json::Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).expect("the OpenAPI document serialises");
    super::schemas::add_bodies(&mut doc);
    doc
}

/// `GET /api/openapi.json`: this API as an OpenAPI 3 document.
#[utoipa::path(get, path = "/api/openapi.json", tag = "operations",
    responses((status = 200, description = "This document", content_type = "application/json")))]
pub(super) async fn get_openapi() -> Response {
    axum::Json(document()).into_response()
}
