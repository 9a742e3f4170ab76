//! The REST handlers: `/api/config`, `/api/config/keys`, `/api/state`, `/api/solve`, `/api/feasibility`,
//! `/api/workspace`, `/api/recording` and `/metrics` (the routes are [`super::router`]'s).
//!
//! Every error is an [`ApiError`] (JSON, see [`super::error`]).

use super::error::ApiError;
use super::state::AppState;
use crate::config::{Config, persist};
use crate::model::Model;
use crate::record::STOP_WAIT;
use crate::wire::{
    ConfigKeys, ConfigSaved, Feasibility, FeasibilityDirection, FeasibilityLimits, ParseError, PlanarFeasibility,
    SectionFeasibility, SectionsFeasibility, SolveOutput, SpatialFeasibility, parse_object, requested_resolver,
    solve_object,
};
use axum::body::Body;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::Value;

/// Largest request body [bytes].
pub(super) const MAX_BODY: usize = 256 * 1024;
/// How long `PUT /api/config` waits for the configuration file to be written: past it the
/// answer says the write has not finished (a slow or hung disk holds only the file).
const PERSIST_WAIT: std::time::Duration = std::time::Duration::from_secs(3);

/// `GET /api/config`: the running configuration as JSON, with the TOML's keys and nesting.
#[utoipa::path(get, path = "/api/config", tag = "configuration",
    responses((status = 200, description = "The running configuration: the TOML's keys and nesting, as JSON", content_type = "application/json")))]
pub(super) async fn get_config(State(state): State<AppState>) -> axum::Json<Config> {
    axum::Json((*state.config()).clone())
}

/// `GET /api/config/keys`: every configuration key with its unit, range and default (the
/// table validation reads), so the dashboard's limits are the server's.
#[utoipa::path(get, path = "/api/config/keys", tag = "configuration",
    responses((status = 200, description = "Every configuration key: path, unit, range, default, one line of doc", content_type = "application/json")))]
pub(super) async fn get_config_keys() -> axum::Json<ConfigKeys> {
    axum::Json(ConfigKeys::table())
}

/// `PUT /api/config`: Bearer token, the whole document (every key GET returns; a missing
/// one is a 422 at its path), the same validation as the loader; a change of a key that
/// cannot apply while the server runs is a 409 naming the keys, so GET never shows a value
/// that is not in force; swapped into the controller first, stored only when it took it.
/// Answers `{"config", "persisted", "note"}`: the change applies whether or not it could be
/// written back to the configuration file ([`write_back`]), and the answer says which.
#[utoipa::path(put, path = "/api/config", tag = "configuration",
    request_body(description = "The whole configuration document, every key GET returns", content_type = "application/json"),
    responses(
        (status = 200, description = "Applied: {\"config\", \"persisted\", \"note\"}", content_type = "application/json"),
        (status = 401, description = "No valid Bearer token"),
        (status = 409, description = "A key that cannot change while the server runs (named), or the drives refuse the swap"),
        (status = 422, description = "An invalid value, named by its key path; the running configuration is unchanged"),
        (status = 429, description = "Too many wrong tokens from this address: Retry-After")),
    security(("bearer" = [])))]
pub(super) async fn put_config(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: String,
) -> Result<Response, ApiError> {
    let auth = headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok());
    if !state.inner.token.matches_bearer(auth) {
        tracing::warn!("PUT /api/config without a valid token");
        return Err(ApiError::Unauthorized);
    }
    let cfg = Config::from_json_str(&body)?;
    let _guard = state.inner.put_lock.lock().await;
    let running = state.config();
    let restart = cfg.restart_only_changes(&running);
    if !restart.is_empty() {
        return Err(ApiError::Conflict(format!(
            "{} cannot change while the server runs: restart the server with the new configuration file",
            restart.join(", ")
        )));
    }
    state.control().swap_config(cfg.clone())?;
    tracing::info!("configuration replaced");
    state.set_config(cfg.clone());
    let (persisted, note) = write_back(&state, &running, &cfg).await;
    // A write that was wanted and did not happen is a warning; persistence off is a choice.
    if persisted || !(running.server.persist_config || cfg.server.persist_config) {
        tracing::info!("configuration: {note}");
    } else {
        tracing::warn!("configuration: {note}");
    }
    Ok(axum::Json(ConfigSaved { config: &cfg, persisted, note }).into_response())
}

/// Write the change from `running` to `accepted` back into the `--config` file when
/// `server.persist_config` is true in either (so the change that turns it on or off is
/// written too); whether every changed value is now in the file, and the note that says so
/// or why not. A write still unfinished after [`PERSIST_WAIT`] is answered as not written
/// (it may still land); writes run one at a time, in the order of the changes.
async fn write_back(state: &AppState, running: &Config, accepted: &Config) -> (bool, String) {
    const LOST: &str = "the change applies now and is lost at restart";
    let Some(path) = state.options().config_file.clone() else {
        return (false, format!("not written to a file: the server runs without --config, so {LOST}"));
    };
    let shown = path.display().to_string();
    if !(running.server.persist_config || accepted.server.persist_config) {
        return (false, format!("not written to {shown}: server.persist_config is false, so {LOST}"));
    }
    let (running, accepted, lock) = (running.clone(), accepted.clone(), state.inner.file_lock.clone());
    let job = tokio::task::spawn_blocking(move || {
        let _one = lock.lock().unwrap_or_else(|e| e.into_inner());
        persist::persist(&path, &running, &accepted)
    });
    match tokio::time::timeout(PERSIST_WAIT, job).await {
        Ok(Ok(Ok(true))) => (true, format!("written to {shown}")),
        Ok(Ok(Ok(false))) => (true, format!("nothing changed: {shown} needs no write")),
        Ok(Ok(Err(e))) => (false, format!("not written: {e}; {LOST}")),
        Ok(Err(_)) => (false, format!("not written to {shown}: the write failed; {LOST}")),
        Err(_) => (
            false,
            format!(
                "not written yet: the write to {shown} has not finished after {} s (a slow or hung disk; it may \
                 still complete); {LOST} unless it does",
                PERSIST_WAIT.as_secs()
            ),
        ),
    }
}

fn bearer(state: &AppState, headers: &HeaderMap) -> Result<(), ApiError> {
    let auth = headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok());
    if state.inner.token.matches_bearer(auth) { Ok(()) } else { Err(ApiError::Unauthorized) }
}

fn recorder_of(state: &AppState) -> Result<&crate::record::Recorder, ApiError> {
    state.control().recorder().ok_or_else(|| ApiError::Unavailable("this server's controller cannot record".into()))
}

/// `GET /api/recording`: Bearer token; the recording's state, path, messages, dropped,
/// bytes, seconds and error.
#[utoipa::path(get, path = "/api/recording", tag = "recording",
    responses(
        (status = 200, description = "The recording's state, path, messages, dropped, bytes, seconds and error", content_type = "application/json"),
        (status = 401, description = "No valid Bearer token")),
    security(("bearer" = [])))]
pub(super) async fn get_recording(State(state): State<AppState>, headers: HeaderMap) -> Result<Response, ApiError> {
    bearer(&state, &headers)?;
    Ok(axum::Json(recorder_of(&state)?.status()).into_response())
}

/// `POST /api/recording`: Bearer token; `{"action": "start", "path": "run.mcap"}` or
/// `{"action": "stop"}`; answers the state after it (as GET).
///
/// A start's `path` is a file name in `server.recordings_dir` ([`crate::record::file_name`]:
/// no directories, no hidden names, ending in `.mcap`; else 400), created new
/// ([`Create::New`]): a name that exists in any form is a 409 naming it, a file that cannot
/// be created a 422 with the reason, a start while recording (or while the last recording
/// still closes) a 409; the loop goes on. A start still creating its file after
/// [`STOP_WAIT`] (a slow or hung disk) is a 202 with the state `"starting"`.
///
/// A stop answers the state the recorder reached: 200 `"off"` (the file is closed, or
/// nothing was recording), 500 `"failed"` with the writer's error (the recording ended on
/// it, before the stop or while closing), 202 `"stopping"` (still closing after
/// [`STOP_WAIT`]; it goes on without the request), 409 while a start is still creating its
/// file (there is nothing to stop yet).
#[utoipa::path(post, path = "/api/recording", tag = "recording",
    request_body(description = "{\"action\": \"start\", \"path\": \"run.mcap\"} or {\"action\": \"stop\"}", content_type = "application/json"),
    responses(
        (status = 200, description = "The state after the start or the stop (as GET)", content_type = "application/json"),
        (status = 202, description = "Still starting or stopping after 3 s (a slow disk); it goes on", content_type = "application/json"),
        (status = 400, description = "Not a start or a stop, or a file name outside server.recordings_dir"),
        (status = 401, description = "No valid Bearer token"),
        (status = 409, description = "The file exists, a recording runs or still closes, or a start is still creating its file"),
        (status = 422, description = "The file cannot be created, with the reason"),
        (status = 500, description = "The recording failed (e.g. a full disk), with the writer's error", content_type = "application/json")),
    security(("bearer" = [])))]
pub(super) async fn post_recording(
    State(state): State<AppState>,
    headers: HeaderMap,
    body: String,
) -> Result<Response, ApiError> {
    use crate::record::{Create, RecordError};
    bearer(&state, &headers)?;
    recorder_of(&state)?;
    let obj = match parse_object(&body) {
        Ok(o) => o,
        Err(ParseError::NotObject(_)) => return Err(ApiError::BadRequest("expected one JSON object".into())),
        Err(e) => return Err(ApiError::BadRequest(e.to_string())),
    };
    if let Some(k) = obj.keys().find(|k| !matches!(k.as_str(), "action" | "path")) {
        return Err(ApiError::BadRequest(format!("unknown key {k:?}: expected \"action\" and, to start, \"path\"")));
    }
    let control = state.control().clone();
    match obj.get("action").and_then(Value::as_str) {
        Some("start") => {
            let Some(name) = obj.get("path").and_then(Value::as_str) else {
                return Err(ApiError::BadRequest(
                    "start needs \"path\": the .mcap file name to write in the recordings directory".into(),
                ));
            };
            let name = crate::record::file_name(name).map_err(|e| ApiError::BadRequest(e.to_string()))?;
            let path = std::path::Path::new(&state.config().server.recordings_dir).join(name);
            let started = tokio::task::spawn_blocking(move || {
                control.recorder().map(|r| r.start(&path, Create::New).map(|()| r.status()))
            });
            let Ok(r) = tokio::time::timeout(STOP_WAIT, started).await else {
                return Ok(accepted(recorder_of(&state)?.status()));
            };
            let r = r.map_err(|_| ApiError::Unavailable("the recorder failed".into()))?;
            match r {
                Some(Ok(s)) => {
                    tracing::info!("recording to {}", s.path.as_deref().unwrap_or(""));
                    Ok(axum::Json(s).into_response())
                }
                Some(Err(RecordError::Busy(p))) => {
                    Err(ApiError::Conflict(format!("already recording to {p}: stop it first")))
                }
                Some(Err(RecordError::Exists(p))) => Err(ApiError::Conflict(format!(
                    "{p} already exists: recordings are created new, never overwritten; choose another name"
                ))),
                Some(Err(e @ (RecordError::Closing(_) | RecordError::Opening(_)))) => {
                    Err(ApiError::Conflict(e.to_string()))
                }
                Some(Err(RecordError::Unavailable)) | None => {
                    Err(ApiError::Unavailable("this server's controller cannot record".into()))
                }
                Some(Err(e @ (RecordError::BadName(..) | RecordError::BadPath(..)))) => {
                    Err(ApiError::BadRequest(e.to_string()))
                }
                Some(Err(e)) => Err(ApiError::Unprocessable(e.to_string())),
            }
        }
        Some("stop") => {
            if obj.contains_key("path") {
                return Err(ApiError::BadRequest("stop takes no \"path\"".into()));
            }
            let s = tokio::task::spawn_blocking(move || {
                control.recorder().map(|r| {
                    r.stop();
                    r.status()
                })
            })
            .await
            .map_err(|_| ApiError::Unavailable("the recorder failed".into()))?;
            let Some(s) = s else {
                return Err(ApiError::Unavailable("this server's controller cannot record".into()));
            };
            match s.state {
                "stopping" => Ok(accepted(s)),
                "failed" => Ok((StatusCode::INTERNAL_SERVER_ERROR, axum::Json(s)).into_response()),
                "off" => Ok(axum::Json(s).into_response()),
                "starting" => Err(ApiError::Conflict(format!(
                    "a start is still creating {} (a slow disk): nothing records yet; stop it once it records",
                    s.path.as_deref().unwrap_or("the file")
                ))),
                // A start from another request between this stop and its answer.
                _ => Err(ApiError::Conflict(format!(
                    "another start began recording to {} meanwhile: stop again to stop it",
                    s.path.as_deref().unwrap_or("a file")
                ))),
            }
        }
        _ => Err(ApiError::BadRequest("\"action\" must be \"start\" or \"stop\"".into())),
    }
}

/// 202 with the recording's state: a start or stop the disk has not let finish yet.
fn accepted(s: crate::record::RecordingStatus) -> Response {
    (StatusCode::ACCEPTED, axum::Json(s)).into_response()
}

#[utoipa::path(get, path = "/api/drives", tag = "control",
    responses((status = 200, description = "Each drive's identity (0x1000, 0x1018, 0x1008), NMT state and bring-up result", content_type = "application/json")))]
pub(super) async fn get_drives(State(state): State<AppState>) -> axum::Json<Value> {
    axum::Json(state.inner.control.drives_json())
}

#[utoipa::path(get, path = "/api/state", tag = "control",
    responses((status = 200, description = "The latest telemetry message, as the WebSocket sends it", content_type = "application/json")))]
pub(super) async fn get_state(State(state): State<AppState>) -> axum::Json<Value> {
    axum::Json(state.telemetry_json())
}

fn current_model(state: &AppState) -> Result<Model, ApiError> {
    Model::from_config(&state.config(), None)
        .map_err(|e| ApiError::Unprocessable(format!("the current configuration has no model: {e}")))
}

/// `POST /api/solve`: one command object, a dry run, the `solve` subcommand's output line.
#[utoipa::path(post, path = "/api/solve", tag = "control",
    request_body(description = "One command object (as a WebSocket command, with an optional \"resolver\")", content_type = "application/json"),
    responses(
        (status = 200, description = "The solve subcommand's output line: q_des, q, clip, tensions, displacements, counts, resolver", content_type = "application/json"),
        (status = 400, description = "Not one JSON object, a repeated key, a body over 256 KiB or not UTF-8"),
        (status = 422, description = "A command the model cannot take, or an unknown resolver")))]
pub(super) async fn post_solve(State(state): State<AppState>, body: Body) -> Result<Response, ApiError> {
    let bytes = axum::body::to_bytes(body, MAX_BODY)
        .await
        .map_err(|_| ApiError::BadRequest(format!("body over {MAX_BODY} bytes")))?;
    let text = std::str::from_utf8(&bytes).map_err(|_| ApiError::BadRequest("body is not UTF-8 text".into()))?;
    let obj = match parse_object(text) {
        Ok(o) => o,
        Err(ParseError::NotObject(_)) => {
            return Err(ApiError::BadRequest("expected one JSON object, a command".into()));
        }
        Err(e) => return Err(ApiError::BadRequest(e.to_string())),
    };
    // `"resolver"` picks another resolver for this dry run; the running one is untouched.
    let mut model = match requested_resolver(&obj).map_err(|e| ApiError::Unprocessable(e.to_string()))? {
        None => current_model(&state)?,
        Some(k) => Model::from_config(&state.config(), Some(k)).map_err(|e| {
            ApiError::Unprocessable(format!("{e} (this design has {} tendons)", state.config().n_tendons()))
        })?,
    };
    let kind = model.resolver.kind();
    let s = solve_object(&mut model, &obj, &["resolver"]).map_err(|e| ApiError::Unprocessable(e.to_string()))?;
    Ok(axum::Json(SolveOutput::new(&s, kind)).into_response())
}

/// Samples of the feasible (kappa, eps) region (Fig. 10).
const PLANAR_SAMPLES: usize = 201;
const SPATIAL_DIRECTIONS: usize = 16;
const SPATIAL_SAMPLES: usize = 51;

/// Per curvature, whether it is producible and its strain range (infinite bounds as null).
type Column = (Vec<bool>, Vec<Option<f64>>, Vec<Option<f64>>);

/// `GET /api/feasibility`: for each sampled curvature, the least and largest strain that
/// tensions within the design's pretension floor can hold (eq. 33 generalised, Fig. 10);
/// `eps_max` null = unbounded, both null = curvature not producible (clipped by eq. 35).
#[utoipa::path(get, path = "/api/feasibility", tag = "model",
    responses(
        (status = 200, description = "The feasible (kappa, eps) region of each section (the paper's Fig. 10)", content_type = "application/json"),
        (status = 422, description = "The running configuration has no model")))]
pub(super) async fn get_feasibility(State(state): State<AppState>) -> Result<Response, ApiError> {
    let cfg = state.config();
    let model = current_model(&state)?;
    let limits = FeasibilityLimits {
        max_curvature: cfg.controller.max_curvature,
        default_eps: model.default_eps,
        min_tension: cfg.controller.min_tension,
    };
    // Several sections: each section's own region (see `SectionView`).
    let mut sections: Vec<SectionFeasibility> = model
        .sections()
        .iter()
        .map(|s| {
            let kmax = s.max_curvature.unwrap_or(cfg.controller.max_curvature);
            region(s.filter, cfg.is_spatial(), kmax, FeasibilityLimits { max_curvature: kmax, ..limits })
        })
        .collect();
    let body = if sections.len() == 1 {
        Feasibility::One(sections.remove(0))
    } else {
        Feasibility::Sections(SectionsFeasibility { spatial: cfg.is_spatial(), sections })
    };
    Ok(axum::Json(body).into_response())
}

/// Points `GET /api/workspace` samples (each one a filter call, off the async threads).
const WORKSPACE_SAMPLES: usize = 2000;

/// `GET /api/workspace`: sampled reachable tip positions for plotting, in the base frame
/// (z along the straight manipulator) [m]: `{"points": [[x, y, z], ...], "spatial", "sections"}`.
#[utoipa::path(get, path = "/api/workspace", tag = "model",
    responses(
        (status = 200, description = "Sampled reachable tips in the base frame [m]: {\"points\", \"spatial\", \"sections\"}", content_type = "application/json"),
        (status = 422, description = "The workspace could not be sampled")))]
pub(super) async fn get_workspace(State(state): State<AppState>) -> Result<Response, ApiError> {
    // One sampling per configuration: a flood of requests costs a lock and a clone each.
    static CACHE: std::sync::Mutex<Option<(crate::config::Config, Value)>> = std::sync::Mutex::new(None);
    let cfg = state.config();
    if let Some((c, v)) = CACHE.lock().unwrap_or_else(|e| e.into_inner()).as_ref() {
        if *c == *cfg {
            return Ok(axum::Json(v.clone()).into_response());
        }
    }
    let mut model = current_model(&state)?;
    let points = tokio::task::spawn_blocking(move || crate::model::workspace(&mut model, WORKSPACE_SAMPLES))
        .await
        .map_err(|e| ApiError::Unprocessable(format!("the workspace could not be sampled: {e}")))?;
    let v =
        serde_json::to_value(crate::wire::Workspace { points, spatial: cfg.is_spatial(), sections: cfg.n_sections() })
            .expect("a workspace serialises");
    *CACHE.lock().unwrap_or_else(|e| e.into_inner()) = Some(((*cfg).clone(), v.clone()));
    Ok(axum::Json(v).into_response())
}

/// The feasible region of one section's `filter` up to curvature `kmax`, as JSON.
fn region(
    filter: &crate::model::filter::InputFilter,
    spatial: bool,
    kmax: f64,
    limits: FeasibilityLimits,
) -> SectionFeasibility {
    let finite = |x: f64| Some(x).filter(|x| x.is_finite());
    let column = |ks: &[[f64; 2]]| -> Column {
        let r: Vec<_> = ks.iter().map(|&k| filter.eps_range(k)).collect();
        (
            r.iter().map(Option::is_some).collect(),
            r.iter().map(|x| x.and_then(|(lo, _)| finite(lo))).collect(),
            r.iter().map(|x| x.and_then(|(_, hi)| finite(hi))).collect(),
        )
    };
    if !spatial {
        let kappa: Vec<f64> =
            (0..PLANAR_SAMPLES).map(|i| -kmax + 2.0 * kmax * i as f64 / (PLANAR_SAMPLES - 1) as f64).collect();
        let ks: Vec<[f64; 2]> = kappa.iter().map(|&k| [k, 0.0]).collect();
        let (producible, eps_min, eps_max) = column(&ks);
        SectionFeasibility::Planar(PlanarFeasibility { spatial: false, kappa, producible, eps_min, eps_max, limits })
    } else {
        let kappa: Vec<f64> = (0..SPATIAL_SAMPLES).map(|i| kmax * i as f64 / (SPATIAL_SAMPLES - 1) as f64).collect();
        let directions = (0..SPATIAL_DIRECTIONS)
            .map(|d| {
                let a = std::f64::consts::TAU * d as f64 / SPATIAL_DIRECTIONS as f64;
                let direction = [a.cos(), a.sin()];
                let ks: Vec<[f64; 2]> = kappa.iter().map(|&m| [m * direction[0], m * direction[1]]).collect();
                let (producible, eps_min, eps_max) = column(&ks);
                FeasibilityDirection { angle_deg: a.to_degrees(), direction, producible, eps_min, eps_max }
            })
            .collect();
        SectionFeasibility::Spatial(SpatialFeasibility { spatial: true, kappa, directions, limits })
    }
}

#[utoipa::path(get, path = "/metrics", tag = "operations",
    responses((status = 200, description = "Prometheus text: loop jitter, overruns, cycles, CAN frames, clients, commands", content_type = "text/plain")))]
pub(super) async fn get_metrics(State(state): State<AppState>) -> Response {
    let text = super::metrics::render(state.counters(), &state.control().metrics());
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4; charset=utf-8")], text).into_response()
}

/// `GET /healthz`: `ok` while the server runs.
#[utoipa::path(get, path = "/healthz", tag = "operations",
    responses((status = 200, description = "ok", content_type = "text/plain")))]
pub(super) async fn get_healthz() -> &'static str {
    "ok"
}
