//! Season evaluations as jobs: what to evaluate (checked), the job's life (queued, running, done,
//! failed or cancelled), its downloads, and the worker's step that claims one job under a lease and
//! runs it. Jobs live in the store, not in memory: a job whose worker dies is taken over by the next
//! worker once its lease has expired.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use chrono::NaiveDate;

use super::{ServiceError, ServiceResult, Services, new_id};
use crate::domain::Owner;
use crate::domain::jobs::{
    EvaluationJob, EvaluationOutput, EvaluationText, JobState, JsonText, Lease, WorkNotice,
};
use crate::evaluation::{self, DailyWindow, EvaluationSpec};
use crate::plots::{self, Format, PLOTS};
use crate::portfolio::{PortfolioHouse, PortfolioJobSpec};

/// The most buildings one portfolio evaluation takes.
pub const MAX_PORTFOLIO_BUILDINGS: usize = 10_000;

/// How evaluation jobs are run (part of the settings tree).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JobSettings {
    /// A worker holds a job this long without renewing; a dead worker's job waits this long
    /// before another takes it over.
    pub lease: Duration,
    /// An idle worker looks for work it was not woken for (expired leases, lost notices) this
    /// often.
    pub poll: Duration,
    /// A job whose workers died this many times is failed rather than taken again.
    pub max_attempts: i64,
    /// Jobs this process runs at once, each on one core (its simulations are sequential): more
    /// evaluation throughput per replica, fewer cores left for FlexRequests while they run.
    pub workers: usize,
    /// Buildings per shard of a portfolio evaluation: the unit that workers of every replica
    /// take (`super::portfolio_shards`). 50 by default: a 1,000-building job is 20 shards, enough
    /// to share over a few replicas, each long enough (seconds) that claiming it costs little.
    pub portfolio_shard_buildings: usize,
    /// Threads a shard's buildings are split over (`None`: the machine's cores).
    pub threads: Option<usize>,
}

impl Default for JobSettings {
    fn default() -> Self {
        Self {
            lease: Duration::from_secs(30),
            poll: Duration::from_secs(1),
            max_attempts: 3,
            workers: 1,
            portfolio_shard_buildings: 50,
            threads: None,
        }
    }
}

impl JobSettings {
    /// Progress is written, and the lease (of the service's clock's time) renewed, this often
    /// while a job runs.
    pub(super) fn heartbeat(&self, clock: &crate::domain::Clock) -> Duration {
        clock.real_span(self.lease / 3).min(Duration::from_secs(1))
    }

    /// Threads one evaluation's buildings are split over.
    pub(super) fn threads(&self) -> usize {
        self.threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from))
            .max(1)
    }
}

/// What a job evaluates, as stored with it: one building's season with the study's requests, a
/// portfolio's seasons without requests, or a calibration. Stored untagged, each kind as its own
/// fields; [`JobSpec::of`] reads it back as the kind its keys say ([`JobKind`]), so the specs
/// stored before portfolios existed read as seasons.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(untagged)]
pub enum JobSpec {
    /// A building's twin fitted to its history (`super::calibrations`).
    Calibration(crate::calibration::CalibrationJobSpec),
    Portfolio(PortfolioJobSpec),
    Season(Box<EvaluationSpec>),
}

/// Which kind of job a stored spec is, told by its keys alone: a portfolio's spec holds every
/// house's parameters (a megabyte for a thousand houses), which a status poll need not read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JobKind {
    /// Its one key is `calibration`.
    Calibration,
    /// It has `buildings`.
    Portfolio,
    /// Anything else (the specs stored before the other kinds existed).
    Season,
}

impl JobKind {
    pub fn of(job: &EvaluationJob) -> Self {
        /// The keys that tell the kinds apart; the rest of the text is skipped unread.
        #[derive(serde::Deserialize)]
        struct Keys {
            calibration: Option<serde::de::IgnoredAny>,
            buildings: Option<serde::de::IgnoredAny>,
        }
        match job.spec.read::<Keys>() {
            Ok(Keys {
                calibration: Some(_),
                ..
            }) => Self::Calibration,
            Ok(Keys {
                buildings: Some(_), ..
            }) => Self::Portfolio,
            _ => Self::Season,
        }
    }
}

/// What a portfolio's status shows of its spec: its buildings' ids, not their houses.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct PortfolioOutline {
    pub buildings: Vec<BuildingOfPortfolio>,
    pub policies: Vec<String>,
    pub start: chrono::NaiveDate,
    pub end: chrono::NaiveDate,
}

/// A portfolio house's building (its parameters skipped unread).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
pub struct BuildingOfPortfolio {
    pub building_id: String,
}

impl PortfolioOutline {
    /// The outline of a portfolio job's spec; `None` for another kind of job.
    pub fn of(job: &EvaluationJob) -> Option<Result<Self, String>> {
        (JobKind::of(job) == JobKind::Portfolio)
            .then(|| job.spec.read().map_err(|e| format!("stored spec: {e}")))
    }
}

impl JobSpec {
    /// The spec stored with `job`, read as the kind its keys say ([`JobKind`]).
    pub fn of(job: &EvaluationJob) -> Result<Self, String> {
        let spec = &job.spec;
        match JobKind::of(job) {
            JobKind::Calibration => spec.read().map(Self::Calibration),
            JobKind::Portfolio => spec.read().map(Self::Portfolio),
            JobKind::Season => spec.read().map(|s| Self::Season(Box::new(s))),
        }
        .map_err(|e| format!("stored spec: {e}"))
    }
}

/// An evaluation to run: one building's season (`building_id`) or a portfolio (`building_ids`).
#[derive(Debug, Clone)]
pub struct NewEvaluation {
    pub building_id: Option<String>,
    pub building_ids: Option<Vec<String>>,
    /// Controllers to evaluate (default: every installed one).
    pub policies: Option<Vec<String>>,
    pub start: Option<NaiveDate>,
    pub end: Option<NaiveDate>,
    /// Only the study's PTU (PT60M) is supported.
    pub isp_duration: Option<String>,
    /// The daily congestion window (default: the study's).
    pub window: Option<DailyWindow>,
}

impl Services {
    /// The evaluation a request describes, with the building's house, or the field at fault.
    pub async fn evaluation_spec(
        &self,
        owner: &Owner,
        body: NewEvaluation,
    ) -> ServiceResult<(String, JobSpec)> {
        let season = match (&body.building_id, &body.building_ids) {
            (Some(_), Some(_)) => {
                return Err(ServiceError::invalid(
                    "building_ids",
                    "give `building_id` (one building's season) or `building_ids` (a portfolio), not both",
                ));
            }
            (None, None) => {
                return Err(ServiceError::invalid(
                    "building_id",
                    "give `building_id` (one building's season) or `building_ids` (a portfolio)",
                ));
            }
            (Some(id), None) => Some(id.clone()),
            (None, Some(_)) => None,
        };
        let available = self.controllers.available();
        let policies = body.policies.unwrap_or_else(|| available.clone());
        Self::check_controller_list(&policies, &available, "policies", "is not installed")?;
        let start = body
            .start
            .unwrap_or(NaiveDate::from_ymd_opt(2024, 1, 1).expect("date"));
        let end = body
            .end
            .unwrap_or(NaiveDate::from_ymd_opt(2024, 4, 1).expect("date"));
        if end <= start {
            return Err(ServiceError::invalid(
                "end",
                format!("the period {start} .. {end} is empty (end exclusive)"),
            ));
        }
        heatflex_env::Period::from_dates(start, end)
            .map_err(|e| ServiceError::invalid("start", e.to_string()))?;
        let buildings = body.building_ids.as_ref().map_or(1, Vec::len);
        let size = buildings
            .saturating_mul(policies.len())
            .saturating_mul((end - start).num_days() as usize);
        let cap = self.settings.max_evaluation_size;
        if size > cap {
            return Err(ServiceError::invalid(
                "policies",
                format!(
                    "{buildings} buildings × {} controllers × {} days is {size} building-days \
                     to simulate; an evaluation may have at most {cap} (setting \
                     `max_evaluation_size`)",
                    policies.len(),
                    (end - start).num_days()
                ),
            ));
        }
        match body.isp_duration.as_deref() {
            None | Some("PT60M") | Some("PT1H") => {}
            Some(other) => {
                return Err(ServiceError::invalid(
                    "isp_duration",
                    format!("`{other}` is not supported for evaluations (PT60M, the study's PTU)"),
                ));
            }
        }
        let Some(building_id) = season else {
            // A portfolio runs each season without requests.
            for (given, field) in [
                (body.window.is_some(), "schedule"),
                (body.isp_duration.is_some(), "isp_duration"),
            ] {
                if given {
                    return Err(ServiceError::invalid(
                        field,
                        "a portfolio evaluation runs without requests: leave it out",
                    ));
                }
            }
            let buildings = self
                .portfolio_houses(owner, body.building_ids.unwrap_or_default())
                .await?;
            let first = buildings[0].building_id.clone();
            return Ok((
                first,
                JobSpec::Portfolio(PortfolioJobSpec {
                    buildings,
                    policies,
                    start,
                    end,
                }),
            ));
        };
        let params = self
            .building(owner, &building_id, Some("building_id"))
            .await?
            .house()
            .map_err(ServiceError::internal)?;
        let window = match body.window {
            None => DailyWindow::STUDY,
            Some(w) => checked_window(w)?,
        };
        Ok((
            building_id,
            JobSpec::Season(Box::new(EvaluationSpec {
                policies,
                start,
                end,
                window,
                params,
            })),
        ))
    }

    /// The houses of a portfolio: each building of the account once, at most
    /// [`MAX_PORTFOLIO_BUILDINGS`].
    async fn portfolio_houses(
        &self,
        owner: &Owner,
        ids: Vec<String>,
    ) -> ServiceResult<Vec<PortfolioHouse>> {
        if ids.is_empty() || ids.len() > MAX_PORTFOLIO_BUILDINGS {
            return Err(ServiceError::invalid(
                "building_ids",
                format!(
                    "give 1 to {MAX_PORTFOLIO_BUILDINGS} buildings ({} given)",
                    ids.len()
                ),
            ));
        }
        let mut seen = std::collections::HashSet::with_capacity(ids.len());
        let mut houses = Vec::with_capacity(ids.len());
        for (i, id) in ids.into_iter().enumerate() {
            let field = format!("building_ids[{i}]");
            if !seen.insert(id.clone()) {
                return Err(ServiceError::invalid(
                    field,
                    format!("building `{id}` is listed twice"),
                ));
            }
            let params = self
                .building(owner, &id, Some(&field))
                .await?
                .house()
                .map_err(ServiceError::internal)?;
            houses.push(PortfolioHouse {
                building_id: id,
                params,
            });
        }
        Ok(houses)
    }
}

/// A congestion window that lies inside a day with an allowed demand 0 ≤ min ≤ max.
fn checked_window(w: DailyWindow) -> ServiceResult<DailyWindow> {
    if w.start_hour >= 24 || w.end_hour > 24 || w.start_hour >= w.end_hour {
        return Err(ServiceError::invalid(
            "schedule.start_hour",
            format!(
                "the window {}:00–{}:00 does not lie inside a day",
                w.start_hour, w.end_hour
            ),
        ));
    }
    if !(w.min_kwh_per_h.is_finite() && w.max_kwh_per_h.is_finite())
        || w.min_kwh_per_h < 0.0
        || w.min_kwh_per_h > w.max_kwh_per_h
    {
        return Err(ServiceError::invalid(
            "schedule.min_kwh_per_h",
            "the allowed demand needs 0 ≤ min_kwh_per_h ≤ max_kwh_per_h",
        ));
    }
    Ok(w)
}

/// Stops a job's heartbeat and tells its simulation to stop when the worker's step ends early
/// (the server stops, the task is aborted).
struct RunningJob {
    cancelled: Arc<AtomicBool>,
    heartbeat: tokio::task::JoinHandle<()>,
}

impl Drop for RunningJob {
    fn drop(&mut self) {
        self.cancelled.store(true, Ordering::Relaxed);
        self.heartbeat.abort();
    }
}

impl Services {
    /// Wakes what a [`WorkNotice`] concerns in this process: every idle evaluation worker (and,
    /// by a stored permit, one about to wait), or the holders of portfolio jobs.
    pub fn wake_for(&self, notice: WorkNotice) {
        match notice {
            WorkNotice::Queued => {
                self.evaluation_wake.notify_waiters();
                self.evaluation_wake.notify_one();
            }
            WorkNotice::ShardEnded => self.shards_changed.notify_waiters(),
        }
    }

    /// Queues an evaluation for the building; a worker picks it up.
    pub async fn create_evaluation(
        &self,
        owner: &Owner,
        body: NewEvaluation,
    ) -> ServiceResult<EvaluationJob> {
        let (building_id, spec) = self.evaluation_spec(owner, body).await?;
        self.queue_job(owner, &building_id, &spec, "evaluations")
            .await
    }

    /// Queues a job (an evaluation or a calibration: `what`, for the refusal at the cap) for a
    /// worker; the account's jobs of both kinds count against `max_jobs_per_account`.
    pub(super) async fn queue_job(
        &self,
        owner: &Owner,
        building_id: &str,
        spec: &JobSpec,
        what: &str,
    ) -> ServiceResult<EvaluationJob> {
        let job = new_job(building_id, spec)?;
        let cap = self.settings.max_jobs_per_account;
        if !self.db.insert_evaluation(owner, &job, cap).await? {
            return Err(ServiceError::AtCap {
                detail: format!(
                    "account `{}` has {cap} jobs (evaluations and calibrations) queued or running, \
                     the most it may have (setting `max_jobs_per_account`): wait for one to \
                     finish or cancel one; {what} are queued again then",
                    owner.as_str()
                ),
                retry_after_s: 60,
            });
        }
        self.wake_for(WorkNotice::Queued);
        Ok(job)
    }

    /// An evaluation job of the owner (a calibration's id is not one).
    pub async fn evaluation(&self, owner: &Owner, id: &str) -> ServiceResult<EvaluationJob> {
        match self.db.evaluation(owner, id).await? {
            Some(job) if JobKind::of(&job) != JobKind::Calibration => Ok(job),
            _ => Err(ServiceError::not_found("evaluation", id, None)),
        }
    }

    /// Cancels a queued or running evaluation (its worker stops at its next heartbeat).
    pub async fn cancel_evaluation(&self, owner: &Owner, id: &str) -> ServiceResult<EvaluationJob> {
        self.evaluation(owner, id).await?;
        match self.db.cancel_evaluation(owner, id).await? {
            None => Err(ServiceError::not_found("evaluation", id, None)),
            Some(true) => self.evaluation(owner, id).await,
            Some(false) => {
                let job = self.evaluation(owner, id).await?;
                Err(ServiceError::Conflict {
                    field: None,
                    detail: format!(
                        "evaluation {id} is {} and cannot be cancelled",
                        job.state.as_str()
                    ),
                })
            }
        }
    }

    /// A finished evaluation (a conflict while it is not done).
    pub async fn finished_evaluation(
        &self,
        owner: &Owner,
        id: &str,
    ) -> ServiceResult<EvaluationJob> {
        let job = self.evaluation(owner, id).await?;
        if job.state != JobState::Done {
            return Err(ServiceError::Conflict {
                field: None,
                detail: format!("evaluation {id} is {}, not done", job.state.as_str()),
            });
        }
        Ok(job)
    }

    /// A finished evaluation's report or table.
    pub async fn evaluation_text(
        &self,
        owner: &Owner,
        id: &str,
        which: EvaluationText,
    ) -> ServiceResult<String> {
        self.finished_evaluation(owner, id).await?;
        // A file the job did not make (a portfolio's days) is not there.
        self.db
            .evaluation_text(owner, id, which)
            .await?
            .ok_or_else(|| ServiceError::not_found("evaluation file", which.file(), None))
    }

    /// A finished evaluation's picture (`name` one of [`PLOTS`], `format` `svg` or `png`).
    pub async fn evaluation_plot(
        &self,
        owner: &Owner,
        id: &str,
        name: &str,
        format: &str,
    ) -> ServiceResult<Vec<u8>> {
        let file = format!("{name}.{format}");
        if !PLOTS.contains(&name) || Format::parse(format).is_none() {
            return Err(ServiceError::not_found("plot", file, None));
        }
        self.finished_evaluation(owner, id).await?;
        self.db
            .evaluation_plot(owner, id, name, format)
            .await?
            .ok_or_else(|| ServiceError::not_found("plot", file, None))
    }

    /// The worker's step: claims one job under `lease` and runs it to its end (done, failed, or
    /// stopped because it was cancelled or taken over). `Ok(false)` when there was nothing to do.
    pub async fn run_next_evaluation(&self, lease: &Lease) -> ServiceResult<bool> {
        let jobs = self.settings.jobs;
        let Some(job) = self.db.claim_evaluation(lease, jobs.max_attempts).await? else {
            return Ok(false);
        };
        tracing::info!(evaluation = %job.id, attempt = job.attempts, "evaluation started");
        let progress = Arc::new(AtomicU64::new(0f64.to_bits()));
        let cancelled = Arc::new(AtomicBool::new(false));
        let running = RunningJob {
            cancelled: Arc::clone(&cancelled),
            heartbeat: tokio::spawn(heartbeat(
                self.clone(),
                job.id.clone(),
                lease.clone(),
                Arc::clone(&progress),
                Arc::clone(&cancelled),
            )),
        };
        let outcome = self
            .evaluate_job(&job, lease, progress, Arc::clone(&cancelled))
            .await;
        drop(running);
        match outcome {
            Ok(out) => {
                if self.db.finish_evaluation(&job.id, lease, &out).await? {
                    crate::telemetry::evaluation_finished("done");
                } else {
                    tracing::warn!(evaluation = %job.id, "finished, but no longer this worker's");
                }
            }
            Err(_) if cancelled.load(Ordering::Relaxed) => {
                tracing::info!(evaluation = %job.id, "stopped: cancelled or taken over");
                crate::telemetry::evaluation_finished("stopped");
            }
            Err(error) => {
                tracing::error!(evaluation = %job.id, %error, "evaluation failed");
                self.db.fail_evaluation(&job.id, lease, &error).await?;
                crate::telemetry::evaluation_finished("failed");
            }
        }
        Ok(true)
    }

    /// Runs a job's evaluation and draws its pictures on a blocking thread.
    async fn evaluate_job(
        &self,
        job: &EvaluationJob,
        lease: &Lease,
        progress: Arc<AtomicU64>,
        cancelled: Arc<AtomicBool>,
    ) -> Result<EvaluationOutput, String> {
        let spec = match JobSpec::of(job)? {
            JobSpec::Season(spec) => *spec,
            JobSpec::Portfolio(spec) => {
                return self
                    .evaluate_portfolio_job(&job.id, spec, lease, progress, cancelled)
                    .await;
            }
            JobSpec::Calibration(spec) => {
                return self.calibrate_job(spec, progress, cancelled).await;
            }
        };
        let (data, controllers) = (Arc::clone(&self.data), Arc::clone(&self.controllers));
        let core = self.admission.job_core().await.map_err(|e| e.to_string())?;
        tokio::task::spawn_blocking(move || {
            let _core = core;
            let results = evaluation::evaluate(&data, &controllers, &spec, |f| {
                progress.store((f * 0.95).to_bits(), Ordering::Relaxed);
                !cancelled.load(Ordering::Relaxed)
            })
            .map_err(|e| format!("{e:#}"))?;
            let mut pictures = Vec::new();
            for plot in PLOTS {
                for (ext, format) in [("svg", Format::Svg), ("png", Format::Png)] {
                    pictures.push((
                        plot.to_owned(),
                        ext.to_owned(),
                        plots::render(&results, plot, format)?,
                    ));
                }
            }
            Ok(EvaluationOutput {
                results: serde_json::to_value(&results).map_err(|e| e.to_string())?,
                report: results.markdown("POST /v1/evaluations"),
                kpis_csv: results.kpi_csv(),
                days_csv: Some(results.days_csv()),
                plots: pictures,
            })
        })
        .await
        .map_err(|e| e.to_string())?
    }
}

/// Renews a running job's lease and records its progress until the job ends; flags the job to
/// stop when it is no longer this worker's (cancelled, or taken over).
async fn heartbeat(
    services: Services,
    id: String,
    lease: Lease,
    progress: Arc<AtomicU64>,
    cancelled: Arc<AtomicBool>,
) {
    let every = services.settings.jobs.heartbeat(&services.settings.clock);
    loop {
        tokio::time::sleep(every).await;
        let fraction = f64::from_bits(progress.load(Ordering::Relaxed));
        match services.db.renew_evaluation(&id, &lease, fraction).await {
            Ok(true) => {}
            Ok(false) => {
                cancelled.store(true, Ordering::Relaxed);
                return;
            }
            // A transient store error: the next beat tries again (the lease outlives a few).
            Err(e) => tracing::warn!(evaluation = %id, error = %e, "cannot renew the lease"),
        }
    }
}

/// A new job's record.
fn new_job(building_id: &str, spec: &JobSpec) -> ServiceResult<EvaluationJob> {
    Ok(EvaluationJob {
        id: new_id(),
        building_id: building_id.to_owned(),
        spec: JsonText::of(spec).map_err(ServiceError::internal)?,
        state: JobState::Queued,
        progress: 0.0,
        error: None,
        results: None,
        attempts: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::portfolio::PortfolioHouse;

    fn job_of(spec: &JobSpec) -> EvaluationJob {
        new_job("b-1", spec).unwrap()
    }

    fn date(d: u32) -> chrono::NaiveDate {
        chrono::NaiveDate::from_ymd_opt(2024, 1, d).unwrap()
    }

    #[test]
    fn a_stored_spec_reads_back_as_its_own_kind_and_a_portfolio_outlines_its_buildings() {
        let season = JobSpec::Season(Box::new(EvaluationSpec {
            policies: vec!["rbc".into()],
            start: date(1),
            end: date(8),
            window: DailyWindow::STUDY,
            params: heatflex_house::params::HouseParams::default(),
        }));
        let portfolio = JobSpec::Portfolio(PortfolioJobSpec {
            buildings: ["b-1", "b-2"]
                .map(|id| PortfolioHouse {
                    building_id: id.into(),
                    params: heatflex_house::params::HouseParams::default(),
                })
                .into(),
            policies: vec!["rbc".into(), "comfort".into()],
            start: date(1),
            end: date(31),
        });
        let calibration = JobSpec::Calibration(crate::calibration::CalibrationJobSpec {
            calibration: crate::calibration::CalibrationTarget {
                owner: "local".into(),
                building_id: "b-1".into(),
                from: chrono::DateTime::UNIX_EPOCH,
                to: chrono::DateTime::UNIX_EPOCH + chrono::Duration::days(21),
                validate_days: 7,
                parameters: Default::default(),
                weather_location: "arlanda".into(),
            },
        });
        for (spec, kind) in [
            (&season, JobKind::Season),
            (&portfolio, JobKind::Portfolio),
            (&calibration, JobKind::Calibration),
        ] {
            let job = job_of(spec);
            assert_eq!(JobKind::of(&job), kind);
            assert_eq!(&JobSpec::of(&job).unwrap(), spec);
            assert_eq!(
                PortfolioOutline::of(&job).is_some(),
                kind == JobKind::Portfolio
            );
        }
        let outline = PortfolioOutline::of(&job_of(&portfolio)).unwrap().unwrap();
        let ids: Vec<_> = outline
            .buildings
            .iter()
            .map(|b| b.building_id.as_str())
            .collect();
        assert_eq!(ids, ["b-1", "b-2"]);
        assert_eq!(
            (outline.policies.len(), outline.start, outline.end),
            (2, date(1), date(31))
        );
        // A spec stored before portfolios existed (no kind's keys) is a season's.
        let old = EvaluationJob {
            spec: JsonText::of(
                &serde_json::json!({"policies": ["rbc"], "start": "2024-01-01",
                "end": "2024-01-08", "window": DailyWindow::STUDY}),
            )
            .unwrap(),
            ..job_of(&season)
        };
        assert_eq!(JobKind::of(&old), JobKind::Season);
        assert!(matches!(JobSpec::of(&old), Ok(JobSpec::Season(_))));
    }
}
