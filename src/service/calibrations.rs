//! Calibrations as jobs: a building's twin fitted to its stored history on the evaluation jobs'
//! machinery (queued, claimed under a lease, progress, cancellation), the report as the job's
//! result, and applying the fitted parameters to the building as a new version.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use chrono::{DateTime, Utc};

use super::evaluations::{JobKind, JobSpec};
use super::{ServiceError, ServiceResult, Services};
use crate::calibration::{self, Prepared, report};
use crate::calibration::{CalibrationJobSpec, CalibrationTarget};
use crate::domain::Owner;
use crate::domain::jobs::{EvaluationJob, EvaluationOutput, EvaluationText, JobState};
use crate::domain::records::Building;
use crate::store::{ParameterVersion, ParametersApplied};

/// The longest history a calibration reads (days).
pub const MAX_CALIBRATION_DAYS: i64 = 366;

/// A calibration to run.
#[derive(Debug, Clone)]
pub struct NewCalibration {
    pub from: DateTime<Utc>,
    pub to: DateTime<Utc>,
    pub validate_days: Option<i64>,
}

/// What applying a calibration did.
#[derive(Debug, Clone)]
pub struct Applied {
    pub building: Building,
    pub version: i64,
    pub previous_version: i64,
}

fn invalid(e: calibration::CalibrationError) -> ServiceError {
    ServiceError::invalid(e.field, e.detail)
}

impl Services {
    /// Queues a calibration of the building to its history over `from..to`, after checking that
    /// the history there can be calibrated on (a 422 naming the problem otherwise).
    pub async fn create_calibration(
        &self,
        owner: &Owner,
        building_id: &str,
        body: NewCalibration,
    ) -> ServiceResult<EvaluationJob> {
        let building = self.building(owner, building_id, None).await?;
        if body.to <= body.from {
            return Err(ServiceError::invalid("to", "`to` must be after `from`"));
        }
        if (body.to - body.from).num_days() > MAX_CALIBRATION_DAYS {
            return Err(ServiceError::invalid(
                "to",
                format!("a calibration reads at most {MAX_CALIBRATION_DAYS} days of history"),
            ));
        }
        let validate_days = body.validate_days.unwrap_or(7);
        let stored = self
            .db
            .intervals(owner, building_id, (body.from, body.to))
            .await?;
        let check = move || {
            Prepared::new(&stored, validate_days)
                .map(|_| ())
                .map_err(invalid)
        };
        tokio::task::spawn_blocking(check)
            .await
            .map_err(ServiceError::internal)??;
        let spec = JobSpec::Calibration(CalibrationJobSpec {
            calibration: CalibrationTarget {
                owner: owner.as_str().to_owned(),
                building_id: building_id.to_owned(),
                from: body.from,
                to: body.to,
                validate_days,
                parameters: building.parameters.clone(),
                weather_location: building.weather_location.clone(),
            },
        });
        self.queue_job(owner, building_id, &spec, "calibrations")
            .await
    }

    /// A calibration job of the owner (an evaluation's id is not one).
    pub async fn calibration(&self, owner: &Owner, id: &str) -> ServiceResult<EvaluationJob> {
        let job = self.db.evaluation(owner, id).await?;
        match job {
            Some(job) if JobKind::of(&job) == JobKind::Calibration => Ok(job),
            _ => Err(ServiceError::not_found("calibration", id, None)),
        }
    }

    /// A finished calibration (a conflict while it is not done).
    async fn finished_calibration(&self, owner: &Owner, id: &str) -> ServiceResult<EvaluationJob> {
        let job = self.calibration(owner, id).await?;
        if job.state != JobState::Done {
            return Err(ServiceError::Conflict {
                field: None,
                detail: format!("calibration {id} is {}, not done", job.state.as_str()),
            });
        }
        Ok(job)
    }

    /// The fitted parameter set of a finished calibration.
    fn fitted_parameters(job: &EvaluationJob) -> ServiceResult<BTreeMap<String, f64>> {
        job.results
            .as_ref()
            .and_then(|r| r.get("parameters"))
            .cloned()
            .map(serde_json::from_value)
            .transpose()
            .map_err(ServiceError::internal)?
            .ok_or_else(|| ServiceError::internal("a finished calibration without parameters"))
    }

    /// A finished calibration's file: `report.md`, `series.csv`, `building.toml`, `fit.svg` or
    /// `fit.png`; its content type and bytes.
    pub async fn calibration_file(
        &self,
        owner: &Owner,
        id: &str,
        file: &str,
    ) -> ServiceResult<(&'static str, Vec<u8>)> {
        let job = self.finished_calibration(owner, id).await?;
        let missing = || ServiceError::not_found("calibration file", file, None);
        let text = |which| async move {
            self.db
                .evaluation_text(owner, id, which)
                .await?
                .ok_or_else(missing)
        };
        Ok(match file {
            "report.md" => (
                "text/markdown; charset=utf-8",
                text(EvaluationText::Report).await?.into_bytes(),
            ),
            // The job's table slot holds the hourly series.
            "series.csv" => (
                "text/csv; charset=utf-8",
                text(EvaluationText::KpisCsv).await?.into_bytes(),
            ),
            "building.toml" => (
                "application/toml",
                report::toml_of(&Self::fitted_parameters(&job)?).into_bytes(),
            ),
            "fit.svg" | "fit.png" => {
                let format = &file[4..];
                let bytes = self
                    .db
                    .evaluation_plot(owner, id, "fit", format)
                    .await?
                    .ok_or_else(missing)?;
                let kind = if format == "svg" {
                    "image/svg+xml"
                } else {
                    "image/png"
                };
                (kind, bytes)
            }
            _ => return Err(missing()),
        })
    }

    /// Makes a finished calibration's parameters the building's: the previous set is kept as a
    /// version, D-prognoses already made stay as they are, later ones use the new set.
    pub async fn apply_calibration(&self, owner: &Owner, id: &str) -> ServiceResult<Applied> {
        let job = self.finished_calibration(owner, id).await?;
        let parameters = Self::fitted_parameters(&job)?;
        let mut house = heatflex_house::HouseParams::default();
        for (name, value) in &parameters {
            house.set(name, *value).map_err(ServiceError::internal)?;
        }
        house.validate().map_err(ServiceError::internal)?;
        let source = format!("calibration {id}");
        match self
            .db
            .apply_parameters(owner, &job.building_id, &parameters, &source)
            .await?
        {
            ParametersApplied::Applied { version, previous } => Ok(Applied {
                building: self.building(owner, &job.building_id, None).await?,
                version,
                previous_version: previous,
            }),
            ParametersApplied::AlreadyApplied(version) => Err(ServiceError::conflict(
                None,
                format!(
                    "calibration {id} was applied already (version {version} of building {})",
                    job.building_id
                ),
            )),
            ParametersApplied::NoBuilding => {
                Err(ServiceError::not_found("building", &job.building_id, None))
            }
        }
    }

    /// The parameter sets the building has had, oldest first; a building never calibrated has
    /// its registration's only.
    pub async fn parameter_versions(
        &self,
        owner: &Owner,
        building_id: &str,
    ) -> ServiceResult<Vec<ParameterVersion>> {
        let building = self.building(owner, building_id, None).await?;
        let versions = self.db.parameter_versions(owner, building_id).await?;
        if versions.is_empty() {
            return Ok(vec![ParameterVersion {
                version: 1,
                parameters: building.parameters,
                source: "registration".into(),
                created_at: building.created_at,
            }]);
        }
        Ok(versions)
    }

    /// Runs a calibration job on a job core: reads the history, fits, draws the picture.
    pub(super) async fn calibrate_job(
        &self,
        spec: CalibrationJobSpec,
        progress: Arc<AtomicU64>,
        cancelled: Arc<AtomicBool>,
    ) -> Result<EvaluationOutput, String> {
        let target = spec.calibration;
        let owner = Owner::parse(&target.owner)?;
        let stored = self
            .db
            .intervals(&owner, &target.building_id, (target.from, target.to))
            .await
            .map_err(|e| e.to_string())?;
        let mut base = heatflex_house::HouseParams::default();
        for (name, value) in &target.parameters {
            base.set(name, *value).map_err(|e| e.to_string())?;
        }
        let location = self
            .find_weather_location(&owner, &target.weather_location)
            .await
            .map_err(|e| e.to_string())?
            .unwrap_or_else(crate::domain::weather::WeatherLocation::shipped);
        // The local days the history spans at the location, a day either side.
        let tz = location.tz();
        let day = |t: DateTime<Utc>, by: i64| {
            t.with_timezone(&tz).date_naive() + chrono::Duration::days(by)
        };
        let submitted = self
            .db
            .submitted_weather(
                &owner,
                &location.name,
                (day(target.from, -1), day(target.to, 1)),
            )
            .await
            .map_err(|e| e.to_string())?;
        let data = Arc::clone(&self.data);
        let core = self.admission.job_core().await.map_err(|e| e.to_string())?;
        tokio::task::spawn_blocking(move || {
            let _core = core;
            let watch = Arc::new(calibration::Watch::default());
            let watcher = {
                let (watch, progress, cancelled) = (
                    Arc::clone(&watch),
                    Arc::clone(&progress),
                    Arc::clone(&cancelled),
                );
                std::thread::spawn(move || {
                    while Arc::strong_count(&watch) > 1 {
                        progress.store(watch.progress().to_bits(), Ordering::Relaxed);
                        if cancelled.load(Ordering::Relaxed) {
                            watch.cancelled.store(true, Ordering::Relaxed);
                        }
                        std::thread::sleep(std::time::Duration::from_millis(100));
                    }
                })
            };
            let outcome = calibration::calibrate(
                &stored,
                base,
                &data,
                (target.validate_days, (&location, &submitted)),
                &watch,
            );
            drop(watch);
            let _ = watcher.join();
            let outcome =
                outcome.map_err(|e| format!("cannot calibrate ({}): {}", e.field, e.detail))?;
            let picture = |format| report::render(&outcome, format).map_err(|e| format!("{e:#}"));
            Ok(EvaluationOutput {
                results: serde_json::to_value(&outcome.report).map_err(|e| e.to_string())?,
                report: report::markdown(&outcome.report),
                kpis_csv: report::series_csv(&outcome),
                days_csv: None,
                plots: vec![
                    (
                        "fit".into(),
                        "svg".into(),
                        picture(crate::plots::Format::Svg)?,
                    ),
                    (
                        "fit".into(),
                        "png".into(),
                        picture(crate::plots::Format::Png)?,
                    ),
                ],
            })
        })
        .await
        .map_err(|e| e.to_string())?
    }
}
