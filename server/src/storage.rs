//! Object storage for uploaded meshes and artifacts: a local directory by default, S3-compatible
//! storage for scale-out, both through the `object_store` crate.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use bytes::Bytes;
use object_store::path::Path as ObjectPath;
use object_store::prefix::PrefixStore;
use object_store::{ObjectStore, ObjectStoreExt, PutPayload};

/// Why the object store could not be opened or could not answer.
#[derive(Debug, thiserror::Error)]
pub enum StorageError {
    #[error("bad artifacts URL {url:?}: {reason}")]
    BadUrl { url: String, reason: String },
    #[error("unsupported artifacts URL {url:?}: use s3://bucket/prefix or a directory")]
    UnsupportedUrl { url: String },
    #[error("cannot configure S3: {0}")]
    S3(#[source] object_store::Error),
    #[error("cannot create {}: {source}", path.display())]
    CreateDir {
        path: PathBuf,
        source: std::io::Error,
    },
    /// An operation on one key failed (`action` is "store", "read" or "delete").
    #[error("cannot {action} {key}: {source}")]
    Object {
        action: &'static str,
        key: String,
        source: object_store::Error,
    },
    /// The store did not answer (the `/readyz` round trip, opening a directory).
    #[error(transparent)]
    Store(#[from] object_store::Error),
}

/// The configured store; keys always start with the tenant id.
#[derive(Clone, Debug)]
pub struct Storage {
    store: Arc<dyn ObjectStore>,
    /// True for the local directory (the initial key file is written beside it).
    pub is_local: bool,
}

impl Storage {
    /// `artifacts_url` `s3://bucket/prefix` selects S3 (endpoint and credentials from the usual
    /// `AWS_*` environment variables, for example `AWS_ENDPOINT_URL` and `AWS_ALLOW_HTTP`);
    /// otherwise the directory `data_dir/objects` is used.
    pub fn open(artifacts_url: Option<&str>, data_dir: &Path) -> Result<Storage, StorageError> {
        let bad_url = |reason: String| StorageError::BadUrl {
            url: artifacts_url.unwrap_or_default().to_string(),
            reason,
        };
        match artifacts_url {
            Some(url) if url.starts_with("s3://") => {
                let parsed = url::Url::parse(url).map_err(|e| bad_url(e.to_string()))?;
                let bucket = parsed
                    .host_str()
                    .ok_or_else(|| bad_url("it names no bucket".into()))?
                    .to_string();
                let s3 = object_store::aws::AmazonS3Builder::from_env()
                    .with_bucket_name(bucket)
                    .build()
                    .map_err(StorageError::S3)?;
                let prefix = parsed.path().trim_matches('/').to_string();
                let store: Arc<dyn ObjectStore> = if prefix.is_empty() {
                    Arc::new(s3)
                } else {
                    Arc::new(PrefixStore::new(s3, prefix))
                };
                Ok(Storage {
                    store,
                    is_local: false,
                })
            }
            Some(url) if url.starts_with("file://") || !url.contains("://") => {
                let dir = url.strip_prefix("file://").unwrap_or(url);
                Self::local(Path::new(dir))
            }
            Some(url) => Err(StorageError::UnsupportedUrl {
                url: url.to_string(),
            }),
            None => Self::local(&data_dir.join("objects")),
        }
    }

    fn local(dir: &Path) -> Result<Storage, StorageError> {
        std::fs::create_dir_all(dir).map_err(|source| StorageError::CreateDir {
            path: dir.to_path_buf(),
            source,
        })?;
        let fs = object_store::local::LocalFileSystem::new_with_prefix(dir)?;
        Ok(Storage {
            store: Arc::new(fs),
            is_local: true,
        })
    }

    pub async fn put(&self, key: &str, bytes: Bytes) -> Result<(), StorageError> {
        self.store
            .put(&ObjectPath::from(key), PutPayload::from(bytes))
            .await
            .map_err(failed("store", key))?;
        Ok(())
    }

    pub async fn get(&self, key: &str) -> Result<Bytes, StorageError> {
        let result = self
            .store
            .get(&ObjectPath::from(key))
            .await
            .map_err(failed("read", key))?;
        result.bytes().await.map_err(failed("read", key))
    }

    /// Deletes `key`; a key that is already gone is not an error.
    pub async fn delete(&self, key: &str) -> Result<(), StorageError> {
        match self.store.delete(&ObjectPath::from(key)).await {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
            Err(e) => Err(failed("delete", key)(e)),
        }
    }

    /// Round trip for `/readyz`: listing is cheap on both backends.
    pub async fn ping(&self) -> Result<(), StorageError> {
        use futures::StreamExt;
        let mut listing = self.store.list(Some(&ObjectPath::from("health")));
        if let Some(item) = listing.next().await {
            item?;
        }
        Ok(())
    }
}

/// The error of `action` on `key`, for `map_err`.
fn failed(action: &'static str, key: &str) -> impl FnOnce(object_store::Error) -> StorageError {
    let key = key.to_string();
    move |source| StorageError::Object {
        action,
        key,
        source,
    }
}

/// The key of a job's uploaded mesh.
pub fn mesh_key(tenant_id: &str, job_id: &str) -> String {
    format!("tenants/{tenant_id}/jobs/{job_id}/input/mesh")
}

/// The key of one artifact of one attempt: attempts never share keys, so a stale attempt cannot
/// overwrite the published one.
pub fn artifact_key(tenant_id: &str, job_id: &str, attempt: i64, name: &str) -> String {
    format!("tenants/{tenant_id}/jobs/{job_id}/attempts/{attempt}/{name}")
}
