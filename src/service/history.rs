//! A building's history: meter uploads checked whole and stored in one transaction, read back as
//! stored or aggregated with the state samples of the same range, and pruned after the retention
//! period.

use chrono::{DateTime, Utc};

use super::{ServiceError, ServiceResult, Services};
use crate::domain::Owner;
use crate::domain::history::{
    Aggregate, HistoryError, MAX_ROWS, MeterBatch, RawRow, Resolution, aggregate,
};
use crate::domain::measurement::Measurement;
use crate::store::IntervalsUpserted;

/// The longest range one read covers (days).
pub const MAX_READ_DAYS: i64 = 366;

/// An upload as received: its rows, and the interval the sender declares, if it does.
pub struct HistoryUpload {
    pub rows: Vec<RawRow>,
    pub interval_s: Option<i64>,
}

/// What an upload stored.
#[derive(Debug, Clone, PartialEq)]
pub struct HistoryWritten {
    pub new: usize,
    pub replaced: usize,
    pub interval_s: i64,
    pub from: DateTime<Utc>,
    pub to: DateTime<Utc>,
}

/// A read: the intervals as stored (`resolution: None`) or aggregated, and the samples.
pub struct HistoryView {
    pub resolution: Option<Resolution>,
    pub intervals: Vec<Aggregate>,
    pub samples: Vec<Measurement>,
}

fn refused(e: HistoryError) -> ServiceError {
    ServiceError::invalid(e.field(), e.detail)
}

impl Services {
    /// Checks an upload of meter intervals and stores all of it, or nothing.
    pub async fn record_history(
        &self,
        owner: &Owner,
        building_id: &str,
        upload: HistoryUpload,
    ) -> ServiceResult<HistoryWritten> {
        let building = self.building(owner, building_id, None).await?;
        let now = self.settings.clock.now();
        // Up to 100,000 rows to check: CPU work, off the async runtime.
        let batch = self
            .blocking(owner, move || {
                Ok(MeterBatch::parse(upload.rows, upload.interval_s, now))
            })
            .await?
            .map_err(refused)?;
        let (from, to) = batch.span();
        match self
            .db
            .upsert_intervals(owner, &building.id, &batch)
            .await?
        {
            IntervalsUpserted::Done { new, replaced } => {
                self.history_changed.send_replace(());
                Ok(HistoryWritten {
                    new,
                    replaced,
                    interval_s: batch.interval_s(),
                    from,
                    to,
                })
            }
            IntervalsUpserted::OtherInterval { start, interval_s } => Err(ServiceError::invalid(
                "interval",
                format!(
                    "intervals of {} min are stored from {} on, inside this upload's span: an \
                     upload of {}-min intervals over them would count their energy twice",
                    interval_s / 60,
                    start.to_rfc3339(),
                    batch.interval_s() / 60
                ),
            )),
        }
    }

    /// The building's intervals and samples in `[from, to)`, the intervals as stored or summed
    /// per bucket of `resolution`.
    pub async fn history(
        &self,
        owner: &Owner,
        building_id: &str,
        (from, to): (DateTime<Utc>, DateTime<Utc>),
        resolution: Option<Resolution>,
    ) -> ServiceResult<HistoryView> {
        let building = self.building(owner, building_id, None).await?;
        if to <= from {
            return Err(ServiceError::invalid("to", "`to` must be after `from`"));
        }
        if (to - from).num_days() > MAX_READ_DAYS {
            return Err(ServiceError::invalid(
                "to",
                format!("one read covers at most {MAX_READ_DAYS} days; read the rest in another"),
            ));
        }
        let stored = self.db.intervals(owner, &building.id, (from, to)).await?;
        let tz = crate::domain::time::parse_time_zone(&building.time_zone)
            .ok_or_else(|| ServiceError::internal("a stored building's time zone"))?;
        // A year of 15-minute rows to sum up: CPU work, off the async runtime.
        let intervals = self
            .blocking(owner, move || Ok(aggregate(&stored, resolution, tz)))
            .await?
            .map_err(refused)?;
        if intervals.len() > MAX_ROWS {
            return Err(ServiceError::invalid(
                "resolution",
                format!(
                    "{} intervals in this range; one read returns at most {MAX_ROWS}: narrow \
                     the range or read a coarser resolution",
                    intervals.len()
                ),
            ));
        }
        let samples = self
            .db
            .measurements(owner, &building.id, (from, to), MAX_ROWS as i64)
            .await?;
        Ok(HistoryView {
            resolution,
            intervals,
            samples,
        })
    }

    /// Removes history older than the retention period, every hour until the process stops (no
    /// retention: returns at once).
    pub async fn run_history_retention(self) {
        let Some(days) = self.settings.history_retention_days else {
            return;
        };
        loop {
            let before = self.settings.clock.now() - chrono::Duration::days(i64::from(days));
            match self.db.prune_history(before).await {
                Ok(0) => {}
                Ok(n) => tracing::info!(removed = n, days, "history past its retention removed"),
                Err(e) => tracing::warn!(error = %e, "history retention"),
            }
            tokio::time::sleep(std::time::Duration::from_secs(3600)).await;
        }
    }
}
