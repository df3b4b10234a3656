//! Prices and CO₂ intensities an aggregator submits per local day of a bidding zone, and the ones
//! a twin's day reads.

use chrono::NaiveDate;

use super::{ServiceError, ServiceResult, Services, now_text};
use crate::domain::records::Building;
use crate::domain::signals::SubmittedSignals;
use crate::domain::{IspDay, Owner};
use crate::flex::signals::horizon_dates;

impl Services {
    /// Stores (or replaces) the owner's signals of `zone`'s local day `date`; `true` when new.
    pub async fn put_signals(
        &self,
        owner: &Owner,
        zone: &str,
        date: NaiveDate,
        price_sek_per_kwh: &[f64],
        co2_g_per_kwh: Option<&[f64]>,
    ) -> ServiceResult<(SubmittedSignals, bool)> {
        let signals =
            SubmittedSignals::new(zone, date, price_sek_per_kwh, co2_g_per_kwh, now_text())
                .map_err(|e| ServiceError::invalid(e.field, e.detail))?;
        let created = self.db.put_signals(owner, &signals).await?;
        Ok((signals, created))
    }

    /// The owner's submitted signals of `zone`'s local day `date`.
    pub async fn signals(
        &self,
        owner: &Owner,
        zone: &str,
        date: NaiveDate,
    ) -> ServiceResult<SubmittedSignals> {
        crate::domain::signals::check_zone(zone)
            .map_err(|e| ServiceError::invalid(e.field, e.detail))?;
        self.db
            .submitted_signals(owner, zone, date, date)
            .await?
            .pop()
            .ok_or_else(|| ServiceError::not_found("signals", format!("{zone}/{date}"), None))
    }

    /// What the owner submitted for the building's zone over the days a twin of `day` simulates.
    pub(super) async fn submitted_for(
        &self,
        owner: &Owner,
        building: &Building,
        day: &IspDay,
    ) -> ServiceResult<Vec<SubmittedSignals>> {
        let (first, last) = horizon_dates(day, &self.settings.twin);
        Ok(self
            .db
            .submitted_signals(owner, &building.bidding_zone, first, last)
            .await?)
    }
}
