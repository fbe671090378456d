//! Object storage for uploaded meshes and artifacts: a local directory by default, S3-compatible
//! storage for scale-out, both through the `object_store` crate.

use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use bytes::Bytes;
use object_store::path::Path as ObjectPath;
use object_store::prefix::PrefixStore;
use object_store::{ObjectStore, ObjectStoreExt, PutPayload};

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
    pub fn open(artifacts_url: Option<&str>, data_dir: &Path) -> anyhow::Result<Storage> {
        match artifacts_url {
            Some(url) if url.starts_with("s3://") => {
                let parsed =
                    url::Url::parse(url).with_context(|| format!("bad artifacts URL {url:?}"))?;
                let bucket = parsed
                    .host_str()
                    .context("the artifacts URL names no bucket")?
                    .to_string();
                let s3 = object_store::aws::AmazonS3Builder::from_env()
                    .with_bucket_name(bucket)
                    .build()
                    .context("cannot configure S3")?;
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
            Some(url) => anyhow::bail!(
                "unsupported artifacts URL {url:?}: use s3://bucket/prefix or a directory"
            ),
            None => Self::local(&data_dir.join("objects")),
        }
    }

    fn local(dir: &Path) -> anyhow::Result<Storage> {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
        let fs = object_store::local::LocalFileSystem::new_with_prefix(dir)?;
        Ok(Storage {
            store: Arc::new(fs),
            is_local: true,
        })
    }

    pub async fn put(&self, key: &str, bytes: Bytes) -> anyhow::Result<()> {
        self.store
            .put(&ObjectPath::from(key), PutPayload::from(bytes))
            .await
            .with_context(|| format!("cannot store {key}"))?;
        Ok(())
    }

    pub async fn get(&self, key: &str) -> anyhow::Result<Bytes> {
        let result = self
            .store
            .get(&ObjectPath::from(key))
            .await
            .with_context(|| format!("cannot read {key}"))?;
        Ok(result.bytes().await?)
    }

    /// Deletes `key`; a key that is already gone is not an error.
    pub async fn delete(&self, key: &str) -> anyhow::Result<()> {
        match self.store.delete(&ObjectPath::from(key)).await {
            Ok(()) | Err(object_store::Error::NotFound { .. }) => Ok(()),
            Err(e) => Err(e.into()),
        }
    }

    /// Round trip for `/readyz`: listing is cheap on both backends.
    pub async fn ping(&self) -> anyhow::Result<()> {
        use futures::StreamExt;
        let mut listing = self.store.list(Some(&ObjectPath::from("health")));
        if let Some(item) = listing.next().await {
            item?;
        }
        Ok(())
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
