//! The API error: every HTTP error the server answers, as axum's examples do it: handlers
//! return `Result<_, ApiError>` and use `?`, and the one [`IntoResponse`] impl writes the
//! status and the JSON body.
//!
//! The body is `{"error": "..."}` (422 on a configuration adds `"issues"`, each with its
//! key `path` and `message`); it describes what was wrong with the request, never an
//! internal detail. A 401 carries `WWW-Authenticate: Bearer`, a 429 `Retry-After`.

use super::control_port::SwapError;
use crate::config::{ConfigError, ConfigIssue};
use crate::wire::ErrorBody;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

/// An API error: a status and a message for the client.
#[derive(Debug)]
pub(super) enum ApiError {
    /// 400: the body is not what the endpoint takes.
    BadRequest(String),
    /// 401: no or a wrong Bearer token.
    Unauthorized,
    /// 403.
    Forbidden(String),
    /// 404.
    NotFound,
    /// 408: the request was not answered within `request_timeout`.
    RequestTimeout,
    /// 409: the controller cannot take the change now.
    Conflict(String),
    /// 422: a configuration that does not validate.
    InvalidConfig(Vec<ConfigIssue>),
    /// 422: a well-formed request with a bad value.
    Unprocessable(String),
    /// 429: the client's address is backed off for wrong tokens; retry after this many seconds.
    BackedOff { retry_after_s: u64 },
    /// 503.
    Unavailable(String),
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, message) = match self {
            ApiError::InvalidConfig(issues) => {
                let body = ErrorBody { error: "invalid configuration", issues: Some(issues) };
                return (StatusCode::UNPROCESSABLE_ENTITY, axum::Json(body)).into_response();
            }
            ApiError::Unauthorized => {
                let message = "missing or wrong operator token (Authorization: Bearer <token>)";
                let mut r = json(StatusCode::UNAUTHORIZED, message);
                r.headers_mut().insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
                return r;
            }
            ApiError::BackedOff { retry_after_s } => {
                let message = format!("too many wrong tokens from this address; retry in {retry_after_s} s");
                let mut r = json(StatusCode::TOO_MANY_REQUESTS, &message);
                r.headers_mut().insert(header::RETRY_AFTER, HeaderValue::from(retry_after_s));
                return r;
            }
            ApiError::BadRequest(m) => (StatusCode::BAD_REQUEST, m),
            ApiError::Forbidden(m) => (StatusCode::FORBIDDEN, m),
            ApiError::NotFound => (StatusCode::NOT_FOUND, "not found".into()),
            ApiError::RequestTimeout => (StatusCode::REQUEST_TIMEOUT, "the request took too long".into()),
            ApiError::Conflict(m) => (StatusCode::CONFLICT, m),
            ApiError::Unprocessable(m) => (StatusCode::UNPROCESSABLE_ENTITY, m),
            ApiError::Unavailable(m) => (StatusCode::SERVICE_UNAVAILABLE, m),
        };
        json(status, &message)
    }
}

/// The one way a JSON error body is written: `{"error": message}` with `status`.
fn json(status: StatusCode, message: &str) -> Response {
    (status, axum::Json(ErrorBody::<()> { error: message, issues: None })).into_response()
}

/// A configuration that does not validate: 422 with its issues.
impl From<ConfigError> for ApiError {
    fn from(e: ConfigError) -> ApiError {
        ApiError::InvalidConfig(e.issues())
    }
}

/// A configuration the controller would not take: 409 (not while the drives are enabled)
/// or 422 (no model can be built from it).
impl From<SwapError> for ApiError {
    fn from(e: SwapError) -> ApiError {
        match e {
            SwapError::Conflict(m) => ApiError::Conflict(m),
            SwapError::Invalid(m) => ApiError::Unprocessable(m),
        }
    }
}
