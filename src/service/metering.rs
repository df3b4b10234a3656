//! Which UFTP Metering messages are due: for every DSO whose contract asks for them, every
//! building with a metering point id on one of its congestion points, and every local day of the
//! last [`METERING_LOOKBACK_DAYS`] that has ended and whose every ISP the history covers, a first
//! revision, or a new one when the day's values changed since the last (a meter correction). The
//! values are the ISP-average powers settlement uses (`domain::settlement::isp_average_power`),
//! so a DSO that settles on heatflex's Metering settles on heatflex's figures.

use chrono::{DateTime, Duration, NaiveDate, Utc};

use crate::domain::time::local_midnight as midnight;

use super::{ServiceError, ServiceResult, Services};
use crate::domain::Owner;
use crate::domain::metering::{Gsrn, MeteredDay, MeteringSent};
use crate::domain::settlement::day_isp_powers;

/// How many past local days are metered, and metered again after a correction: a monthly
/// settlement's month and some days of slack. A correction older than this is not sent again.
pub const METERING_LOOKBACK_DAYS: i64 = 40;

/// One Metering revision to send.
#[derive(Debug, Clone, PartialEq)]
pub struct MeteringDue {
    pub owner: Owner,
    pub dso_domain: String,
    pub building_id: String,
    pub congestion_point: String,
    pub ean: Gsrn,
    pub period: NaiveDate,
    pub time_zone: String,
    /// `PT15M` and the like.
    pub isp_duration: String,
    pub revision: i64,
    pub values: MeteredDay,
}

impl Services {
    /// The Metering revisions due now (`crate::uftp::metering` sends them).
    pub async fn metering_due(&self) -> ServiceResult<Vec<MeteringDue>> {
        let now = self.settings.clock.now();
        let mut due = Vec::new();
        for dso in self.db.participants().await? {
            if dso.role != "DSO" {
                continue;
            }
            let contract = self.stored_contract(&dso.domain, &dso.role).await?;
            if !contract.metering_messages {
                continue;
            }
            let isp_s = i64::from(contract.metering_isp_minutes) * 60;
            for point in &dso.congestion_points {
                for (owner, building) in self.db.metered_buildings(point).await? {
                    due.extend(
                        self.building_metering_due(&owner, &building, &dso.domain, isp_s, now)
                            .await?,
                    );
                }
            }
        }
        Ok(due)
    }

    async fn building_metering_due(
        &self,
        owner: &Owner,
        building: &crate::domain::records::Building,
        dso_domain: &str,
        isp_s: i64,
        now: DateTime<Utc>,
    ) -> ServiceResult<Vec<MeteringDue>> {
        let broken = |what: String| {
            ServiceError::internal(anyhow::anyhow!("building {}: {what}", building.id))
        };
        let ean: Gsrn = building
            .ean
            .as_deref()
            .unwrap_or_default()
            .parse()
            .map_err(broken)?;
        let tz = crate::domain::time::parse_time_zone(&building.time_zone)
            .ok_or_else(|| broken(format!("time zone {}", building.time_zone)))?;
        let today = now.with_timezone(&tz).date_naive();
        let first = today - Duration::days(METERING_LOOKBACK_DAYS);
        let (Some(from), Some(to)) = (midnight(tz, first), midnight(tz, today)) else {
            return Ok(Vec::new());
        };
        let intervals = self.db.intervals(owner, &building.id, (from, to)).await?;
        // A sample is the mean power of the control step before it: the last ISP's is at midnight.
        let limit =
            (METERING_LOOKBACK_DAYS + 1) * 86_400 / crate::domain::settlement::SAMPLE_STEP_S * 2;
        let samples = self
            .db
            .measurements(
                owner,
                &building.id,
                (from, to + Duration::seconds(1)),
                limit,
            )
            .await?;
        if intervals.is_empty() && samples.is_empty() {
            return Ok(Vec::new());
        }
        let isp_duration = format!("PT{}M", isp_s / 60);
        let sent: std::collections::HashMap<String, (i64, String)> = self
            .db
            .latest_meterings(dso_domain, ean.as_str(), &first.to_string())
            .await?
            .into_iter()
            .map(|(period, revision, digest)| (period, (revision, digest)))
            .collect();
        let mut due = Vec::new();
        for day in first.iter_days().take_while(|d| *d < today) {
            let (Some(start), Some(end)) = (
                midnight(tz, day),
                day.succ_opt().and_then(|d| midnight(tz, d)),
            ) else {
                continue;
            };
            let Some(powers) = day_isp_powers(&intervals, &samples, (start, end), isp_s)
                .into_iter()
                .collect::<Option<Vec<f64>>>()
            else {
                continue;
            };
            let values = MeteredDay::of(&powers, isp_s);
            let period = day.to_string();
            let revision = match sent.get(&period) {
                Some((_, digest)) if *digest == values.digest() => continue,
                Some((revision, _)) => revision + 1,
                None => 1,
            };
            due.push(MeteringDue {
                owner: owner.clone(),
                dso_domain: dso_domain.to_owned(),
                building_id: building.id.clone(),
                congestion_point: building.congestion_point.clone(),
                ean: ean.clone(),
                period: day,
                time_zone: building.time_zone.clone(),
                isp_duration: isp_duration.clone(),
                revision,
                values,
            });
        }
        Ok(due)
    }

    /// The Metering revisions sent for a building's local days `from..=to`, with the DSOs'
    /// answers.
    pub async fn meterings_sent(
        &self,
        owner: &Owner,
        building_id: &str,
        (from, to): (NaiveDate, NaiveDate),
    ) -> ServiceResult<Vec<MeteringSent>> {
        let building = self.building(owner, building_id, None).await?;
        let after = to.succ_opt().unwrap_or(to);
        Ok(self
            .db
            .meterings_sent(owner, &building.id, (&from.to_string(), &after.to_string()))
            .await?)
    }
}
