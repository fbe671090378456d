//! The browser workbench: the page at `/` and its files under `/web/`, embedded in the binary at build time.
//!
//! Everything the page loads is in `server/web/` (three.js vendored by `tools/vendor-three.sh`),
//! so it works with no internet. The page's Content-Security-Policy allows scripts, styles and
//! requests from this origin only, plus the one inline script, the import map, by its hash.

use axum::Router;
use axum::extract::Path;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use base64::Engine;
use sha2::{Digest, Sha256};

use super::AppState;
use crate::error::ApiError;

/// The files of `server/web/`, in the binary in every profile (`debug-embed`), so the tests
/// serve what a release serves.
#[derive(rust_embed::Embed)]
#[folder = "web/"]
pub struct Assets;

/// `GET /` and `GET /web/{path}`; open, like `/openapi.json`: the page asks for the key itself.
pub fn router() -> Router<AppState> {
    Router::new()
        .route("/", get(index))
        .route("/web/{*path}", get(asset))
}

/// The import map of index.html: the one inline script, allowed by its hash.
fn import_map(html: &str) -> Option<&str> {
    let open = r#"<script type="importmap">"#;
    let start = html.find(open)? + open.len();
    let end = start + html[start..].find("</script>")?;
    Some(&html[start..end])
}

/// The page's Content-Security-Policy.
pub fn content_security_policy(html: &str) -> String {
    let script_hash = import_map(html)
        .map(|map| {
            let digest = Sha256::digest(map.as_bytes());
            format!(
                " 'sha256-{}'",
                base64::engine::general_purpose::STANDARD.encode(digest)
            )
        })
        .unwrap_or_default();
    format!(
        "default-src 'none'; script-src 'self'{script_hash}; style-src 'self'; img-src 'self' data: blob:; \
         connect-src 'self'; base-uri 'none'; form-action 'none'; frame-ancestors 'none'"
    )
}

async fn index(headers: HeaderMap) -> Result<Response, ApiError> {
    let mut r = file_response("index.html", &headers)?;
    let html = Assets::get("index.html")
        .map(|f| String::from_utf8_lossy(&f.data).into_owned())
        .unwrap_or_default();
    let h = r.headers_mut();
    if let Ok(csp) = HeaderValue::from_str(&content_security_policy(&html)) {
        h.insert(header::CONTENT_SECURITY_POLICY, csp);
    }
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    Ok(r)
}

async fn asset(Path(path): Path<String>, headers: HeaderMap) -> Result<Response, ApiError> {
    file_response(&path, &headers)
}

/// One embedded file with its media type and its sha256 as ETag; `If-None-Match` with that tag
/// answers 304. Browsers revalidate every time (`no-cache`), so a new binary's files are seen at once.
fn file_response(path: &str, headers: &HeaderMap) -> Result<Response, ApiError> {
    let file = Assets::get(path).ok_or_else(|| ApiError::not_found("file"))?;
    let etag = format!("\"{}\"", hex::encode(file.metadata.sha256_hash()));
    let etag_value = HeaderValue::from_str(&etag).map_err(|e| ApiError::Internal(e.into()))?;
    let fresh = headers
        .get(header::IF_NONE_MATCH)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.split(',').any(|t| t.trim() == etag));
    let mut r = if fresh {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        let media = HeaderValue::from_str(file.metadata.mimetype())
            .unwrap_or(HeaderValue::from_static("application/octet-stream"));
        let mut r = file.data.into_owned().into_response();
        r.headers_mut().insert(header::CONTENT_TYPE, media);
        r
    };
    let h = r.headers_mut();
    h.insert(header::ETAG, etag_value);
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    Ok(r)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(path: &str) -> String {
        let file = Assets::get(path).unwrap_or_else(|| panic!("{path} is not embedded"));
        String::from_utf8(file.data.into_owned()).unwrap()
    }

    #[test]
    fn every_vendored_file_is_embedded_with_the_recorded_checksum() {
        let sums = text("vendor/three/SHA256SUMS");
        let mut n = 0;
        for line in sums.lines() {
            let (sum, name) = line.split_once("  ").expect("sha256sum format");
            let file = Assets::get(&format!("vendor/three/{name}"))
                .unwrap_or_else(|| panic!("{name} is not embedded"));
            assert_eq!(hex::encode(file.metadata.sha256_hash()), sum, "{name}");
            n += 1;
        }
        assert!(n >= 7, "{n} files in SHA256SUMS");
        assert!(text("vendor/three/LICENSE").contains("MIT License"));
        assert!(text("vendor/three/VENDOR.txt").contains("version: "));
    }

    /// Every `/web/...` path in the page, its import map and the `./x.js` imports of its own
    /// modules names an embedded file, and the page's own files name no other origin.
    #[test]
    fn the_page_loads_only_embedded_files() {
        let own: Vec<String> = Assets::iter()
            .filter(|p| !p.starts_with("vendor/"))
            .map(|p| p.into_owned())
            .collect();
        assert!(own.iter().any(|p| p == "index.html"));
        let mut referenced = Vec::new();
        for path in &own {
            let body = text(path);
            assert!(
                !body.contains("http://") && !body.contains("https://") && !body.contains("//cdn"),
                "{path} names another origin"
            );
            for piece in body.split(['"', '\'']) {
                if let Some(rest) = piece.strip_prefix("/web/") {
                    referenced.push(rest.to_string());
                }
                if let Some(rest) = piece.strip_prefix("./")
                    && rest.ends_with(".js")
                {
                    let dir = path.rsplit_once('/').map_or("", |(d, _)| d);
                    referenced.push(format!("{dir}/{rest}"));
                }
            }
        }
        assert!(referenced.len() >= 8, "{referenced:?}");
        for path in referenced {
            // The import map's "three/addons/" is a folder prefix.
            if path.ends_with('/') {
                assert!(Assets::iter().any(|p| p.starts_with(&path)), "{path}");
            } else {
                assert!(
                    Assets::get(&path).is_some(),
                    "{path} is referenced but not embedded"
                );
            }
        }
    }

    #[test]
    fn the_policy_allows_exactly_the_import_map() {
        let html = text("index.html");
        let map = import_map(&html).expect("index.html has an import map");
        let parsed: serde_json::Value = serde_json::from_str(map).unwrap();
        assert!(parsed["imports"]["three"].is_string());
        let csp = content_security_policy(&html);
        let digest = base64::engine::general_purpose::STANDARD.encode(Sha256::digest(map));
        assert!(csp.contains(&format!("'sha256-{digest}'")), "{csp}");
        assert!(csp.contains("default-src 'none'") && !csp.contains("unsafe"));
        // Exactly one inline script: the import map (the module is loaded by src).
        assert_eq!(html.matches("<script").count(), 2);
        assert_eq!(html.matches("<script type=\"module\" src=").count(), 1);
    }
}
