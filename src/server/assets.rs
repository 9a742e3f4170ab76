//! The dashboard's files (`web/`), compiled in and served when the web directory has no
//! such file, so the binary alone is a working console from any directory. A file in the
//! web directory (`ServerOptions::web_dir`) overrides its compiled-in copy.

use axum::http::{Uri, header};
use axum::response::{IntoResponse, Response};

/// One compiled-in file: its URL path, `Content-Type` and contents.
struct Asset {
    path: &'static str,
    content_type: &'static str,
    body: &'static str,
}

const HTML: &str = "text/html; charset=utf-8";
const CSS: &str = "text/css; charset=utf-8";
const JS: &str = "text/javascript; charset=utf-8";

macro_rules! asset {
    ($path:literal, $type:expr) => {
        Asset { path: $path, content_type: $type, body: include_str!(concat!("../../web", $path)) }
    };
}

/// Every file of the dashboard (the ES modules of `web/js/` included).
const ASSETS: &[Asset] = &[
    asset!("/index.html", HTML),
    asset!("/style.css", CSS),
    asset!("/js/main.js", JS),
    asset!("/js/fields.js", JS),
    asset!("/js/state.js", JS),
    asset!("/js/connection.js", JS),
    asset!("/js/controls.js", JS),
    asset!("/js/tensions.js", JS),
    asset!("/js/shape.js", JS),
    asset!("/js/feasible.js", JS),
    asset!("/js/config-form.js", JS),
    asset!("/js/status.js", JS),
    asset!("/js/dom.js", JS),
    asset!("/js/format.js", JS),
    asset!("/js/http.js", JS),
    asset!("/js/messages.js", JS),
    asset!("/js/backbone.js", JS),
    asset!("/js/section-pads.js", JS),
    asset!("/js/sections.js", JS),
    asset!("/js/recording.js", JS),
    asset!("/js/plant.js", JS),
    asset!("/js/cartesian.js", JS),
    asset!("/js/cartesian-views.js", JS),
    asset!("/js/cartesian-input.js", JS),
    asset!("/js/cartesian-stream.js", JS),
];

/// The compiled-in file at a URL path (`/` is `/index.html`).
fn find(path: &str) -> Option<&'static Asset> {
    let path = if path == "/" { "/index.html" } else { path };
    ASSETS.iter().find(|a| a.path == path)
}

/// The compiled-in dashboard when the web directory has no such file; 404 elsewhere.
pub(super) async fn builtin(uri: Uri) -> Response {
    match find(uri.path()) {
        Some(a) => ([(header::CONTENT_TYPE, a.content_type)], a.body).into_response(),
        None => super::error::ApiError::NotFound.into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::ASSETS;

    /// Every module of `web/js/` is compiled in: one left out loads only where the server
    /// finds the web directory, and the binary alone would serve a console whose imports fail.
    #[test]
    fn every_module_of_web_js_is_compiled_in() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/web/js");
        let mut missing = Vec::new();
        for entry in std::fs::read_dir(dir).unwrap() {
            let name = entry.unwrap().file_name().into_string().unwrap();
            let path = format!("/js/{name}");
            if name.ends_with(".js") && !ASSETS.iter().any(|a| a.path == path) {
                missing.push(path);
            }
        }
        assert!(missing.is_empty(), "in web/js/ but not in ASSETS: {missing:?}");
    }
}
