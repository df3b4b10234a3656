//! D-prognosis accuracy: each local day's first D-prognosis of a building (the day-ahead one,
//! before any revision) held against the building's history, ISP by ISP (`domain::accuracy`);
//! per building and month as a report, and across buildings as distributions for `/metrics`.

use chrono::{Duration, NaiveDate, Utc};

use super::prognoses::expand_prognosis;
use super::settlements::month_days;
use super::{ServiceError, ServiceResult, Services};
use crate::domain::Owner;
use crate::domain::accuracy::{Accuracy, quantile};
use crate::domain::records::{Building, DPrognosis, PrognosisSource};
use crate::domain::settlement::{SAMPLE_STEP_S, day_isp_powers};
use crate::domain::time::local_midnight as midnight;

/// The most D-prognoses read per building and report (a month of hourly revisions is 744).
const PROGNOSES_PER_REPORT: i64 = 5_000;

/// One day's first D-prognosis held against the history.
#[derive(Debug, Clone, PartialEq)]
pub struct DayAccuracy {
    pub period: NaiveDate,
    pub d_prognosis_id: String,
    pub isp_duration: String,
    pub source: PrognosisSource,
    /// ISPs of the day (the covered ones are `accuracy.isps`).
    pub day_isps: usize,
    pub accuracy: Accuracy,
}

/// A building's D-prognosis accuracy over some days.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildingAccuracy {
    pub building_id: String,
    pub days: Vec<DayAccuracy>,
    pub total: Accuracy,
}

/// How the buildings' accuracy over the last days is spread, for `/metrics`.
#[derive(Debug, Clone, PartialEq)]
pub struct AccuracySpread {
    /// Buildings with at least one covered ISP.
    pub buildings: usize,
    /// (quantile, MAE W, bias W, WAPE) at the 10th, 50th and 90th percentiles.
    pub quantiles: Vec<(f64, f64, f64, Option<f64>)>,
}

/// How many ended local days the `/metrics` distributions cover.
pub const SPREAD_DAYS: i64 = 7;

impl Services {
    /// A building's accuracy over its local days `from..to`.
    async fn building_accuracy(
        &self,
        owner: &Owner,
        building: &Building,
        (from, to): (NaiveDate, NaiveDate),
    ) -> ServiceResult<BuildingAccuracy> {
        let broken = |what: String| {
            ServiceError::internal(anyhow::anyhow!("building {}: {what}", building.id))
        };
        let tz = crate::domain::time::parse_time_zone(&building.time_zone)
            .ok_or_else(|| broken(format!("time zone {}", building.time_zone)))?;
        let (Some(start), Some(end)) = (midnight(tz, from), midnight(tz, to)) else {
            return Err(broken("no local midnight".into()));
        };
        let mut first: Vec<DPrognosis> = Vec::new();
        for p in self
            .db
            .prognoses_between(owner, &building.id, (from, to), PROGNOSES_PER_REPORT)
            .await?
        {
            // A congestion point's summed prognosis is filed under its first building: not this
            // building's own.
            if p.parts.is_empty() && first.last().is_none_or(|f| f.period != p.period) {
                first.push(p);
            }
        }
        if first.is_empty() {
            return Ok(BuildingAccuracy {
                building_id: building.id.clone(),
                days: Vec::new(),
                total: Accuracy::default(),
            });
        }
        let intervals = self.db.intervals(owner, &building.id, (start, end)).await?;
        let days_long = (to - from).num_days().max(1);
        let samples = self
            .db
            .measurements(
                owner,
                &building.id,
                (start, end + Duration::seconds(1)),
                (days_long + 1) * 86_400 / SAMPLE_STEP_S * 2,
            )
            .await?;
        let mut days = Vec::with_capacity(first.len());
        for p in first {
            let isp_s = crate::domain::time::parse_isp_duration(&p.isp_duration)
                .ok_or_else(|| broken(format!("ISP duration {}", p.isp_duration)))?;
            let (Some(day_start), Some(day_end)) = (
                midnight(tz, p.period),
                p.period.succ_opt().and_then(|d| midnight(tz, d)),
            ) else {
                continue;
            };
            let actual = day_isp_powers(&intervals, &samples, (day_start, day_end), isp_s);
            let forecast = expand_prognosis(&p.isps, actual.len())?;
            days.push(DayAccuracy {
                period: p.period,
                d_prognosis_id: p.id,
                isp_duration: p.isp_duration,
                source: p.source,
                day_isps: actual.len(),
                accuracy: Accuracy::of(forecast.iter().map(|f| *f as f64).zip(actual), isp_s),
            });
        }
        let total = Accuracy::combine(days.iter().map(|d| &d.accuracy));
        Ok(BuildingAccuracy {
            building_id: building.id.clone(),
            days,
            total,
        })
    }

    /// A building's D-prognosis accuracy over a month (`YYYY-MM`), day by day.
    pub async fn prognosis_accuracy(
        &self,
        owner: &Owner,
        building_id: &str,
        month: &str,
    ) -> ServiceResult<BuildingAccuracy> {
        let days = month_days(month)?;
        let building = self.building(owner, building_id, None).await?;
        self.building_accuracy(owner, &building, days).await
    }

    /// Every building's D-prognosis accuracy over a month, without the days.
    pub async fn accuracy_report(
        &self,
        owner: &Owner,
        month: &str,
    ) -> ServiceResult<Vec<BuildingAccuracy>> {
        let days = month_days(month)?;
        let mut report = Vec::new();
        for building in self.all_buildings(owner).await? {
            let mut a = self.building_accuracy(owner, &building, days).await?;
            a.days.clear();
            report.push(a);
        }
        Ok(report)
    }

    async fn all_buildings(&self, owner: &Owner) -> ServiceResult<Vec<Building>> {
        const PAGE: i64 = 500;
        let mut all = Vec::new();
        loop {
            let (page, _) = self.db.buildings(owner, PAGE, all.len() as i64).await?;
            let n = page.len() as i64;
            all.extend(page);
            if n < PAGE {
                return Ok(all);
            }
        }
    }

    /// The spread across every account's buildings of their accuracy over the last
    /// [`SPREAD_DAYS`] local days before today (today's date in UTC).
    pub async fn accuracy_spread(&self) -> ServiceResult<AccuracySpread> {
        let today = self.settings.clock.now().with_timezone(&Utc).date_naive();
        let days = (today - Duration::days(SPREAD_DAYS), today);
        let mut per_building = Vec::new();
        for (owner, _) in self.db.accounts().await? {
            for building in self.all_buildings(&owner).await? {
                let a = self.building_accuracy(&owner, &building, days).await?.total;
                if a.isps > 0 {
                    per_building.push(a);
                }
            }
        }
        let of = |f: fn(&Accuracy) -> Option<f64>, q| {
            quantile(&per_building.iter().filter_map(f).collect::<Vec<_>>(), q)
        };
        Ok(AccuracySpread {
            buildings: per_building.len(),
            quantiles: [0.1, 0.5, 0.9]
                .into_iter()
                .filter_map(|q| {
                    Some((
                        q,
                        of(|a| Some(a.mae_w), q)?,
                        of(|a| Some(a.bias_w), q)?,
                        of(|a| a.wape, q),
                    ))
                })
                .collect(),
        })
    }
}
