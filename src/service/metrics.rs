//! The operators' metrics: what this process counted, and the gauges read from the database at
//! the scrape (so that every replica on one database reports the same outbox depth and jobs).

use super::{ServiceResult, Services};
use crate::domain::jobs::JobState;

impl Services {
    /// The Prometheus text of a scrape.
    pub async fn metrics_text(&self) -> ServiceResult<String> {
        let outbox = self.db.outbox_depth().await?;
        let counted = self.db.evaluation_counts().await?;
        // Every state, zero when no job is in it, so a gauge drops back when its jobs move on.
        let jobs: Vec<(String, i64)> = JobState::ALL
            .iter()
            .map(|state| {
                let n = counted
                    .iter()
                    .find(|(s, _)| s == state.as_str())
                    .map_or(0, |(_, n)| *n);
                (state.as_str().to_owned(), n)
            })
            .collect();
        crate::telemetry::database_gauges(outbox, &jobs);
        Ok(crate::telemetry::render())
    }
}
