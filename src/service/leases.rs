//! Holding a lease while work runs.

/// Renews a lease every `beat` until `renew` says it was lost (or the task is aborted, when the
/// work it covers ends).
pub fn keep_renewing<F, Fut>(
    beat: std::time::Duration,
    what: &'static str,
    renew: F,
) -> tokio::task::JoinHandle<()>
where
    F: Fn() -> Fut + Send + 'static,
    Fut: std::future::Future<Output = Result<bool, sqlx::Error>> + Send,
{
    tokio::spawn(async move {
        loop {
            tokio::time::sleep(beat).await;
            match renew().await {
                Ok(true) => {}
                Ok(false) => return,
                Err(e) => tracing::warn!(error = %e, "renewing the lease of {what}"),
            }
        }
    })
}
