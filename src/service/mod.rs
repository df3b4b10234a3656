//! The use cases of heatflex, as functions on one [`Services`] value: register a building, make or
//! accept a D-prognosis, answer a FlexRequest, place an order, keep the participant registry,
//! run season evaluations as jobs. Every use case on a household's records names its
//! [`Owner`](crate::domain::Owner).
//! Both faces (the JSON API and the UFTP agent) call these and translate the typed results and
//! [`ServiceError`]s into their own wire formats. Simulation runs on blocking threads here.

pub mod access;
pub mod accuracy;
mod admission;
mod buildings;
mod calibrations;
mod day_ahead;
pub mod delivery;
mod error;
mod evaluations;
mod flex;
pub mod gateway;
mod history;
mod leases;
mod measurements;
pub mod metering;
mod metrics;
mod offer_views;
mod orders;
mod participants;
mod portfolio_shards;
mod prognoses;
mod references;
pub mod settlements;
mod signals;
mod weather;

use std::sync::Arc;

use heatflex_house::Dataset;

pub use access::SignedLink;
pub use admission::{Admission, AdmissionSettings};
pub use buildings::{BuildingSettings, NewBuilding};
pub use calibrations::{Applied, NewCalibration};
pub use day_ahead::DayAheadMade;
pub use error::{ServiceError, ServiceResult};
pub use evaluations::{JobKind, JobSettings, JobSpec, NewEvaluation, PortfolioOutline};
pub use flex::Answered;
pub use history::{HistoryUpload, HistoryView, HistoryWritten, MAX_READ_DAYS};
pub use leases::keep_renewing;
pub use measurements::NewMeasurement;
pub use offer_views::{OfferView, option_label};
pub use orders::{NewOrder, Ordered};
pub use participants::check_participant_entry;
pub use prognoses::{NewPrognosis, check_isp_runs};

use crate::controllers::Controllers;
use crate::domain::Clock;
use crate::domain::IspDay;
use crate::domain::access::LinkKey;
use crate::domain::measurement::Measurement;
use crate::domain::records::Building;
use crate::domain::signals::SubmittedSignals;
use crate::flex::offers::{OfferSettings, Pricing};
use crate::flex::signals::DayOutside;
use crate::flex::twin::{TwinCache, TwinCacheSizes, TwinSettings};
use crate::store::Database;

/// How the use cases behave (part of the settings tree, `crate::config`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServiceSettings {
    pub twin: TwinSettings,
    pub pricing: Pricing,
    pub offers: OfferSettings,
    /// An offer is valid this long (and never past the request's expiration).
    pub offer_validity_minutes: i64,
    /// The least time between answering a FlexRequest and the start of a requested ISP: the
    /// DSO's order and the dispatch to the house have to fit in it (minutes).
    pub dispatch_lead_minutes: i64,
    pub jobs: JobSettings,
    /// How much simulation runs at once, per process and per account.
    pub admission: AdmissionSettings,
    /// The most buildings on one congestion point a FlexRequest simulates (each is a twin run
    /// per controller); a request for a larger point gets 422 naming this cap.
    pub max_buildings_per_point: usize,
    /// The most buildings of a congestion point whose runs go together in one batch (their
    /// plants stepped in lanes, their policy asked once per step for all): 1 simulates house by
    /// house. It is also the piece of a point that one core takes at a time. 32 by default:
    /// larger batches were slower in `cargo bench --bench congestion_point` (the runs' states
    /// no longer stay in the processor's caches between steps).
    pub point_batch_buildings: usize,
    /// The most building-days × controllers one evaluation job may simulate; a larger one gets
    /// 422 naming this cap.
    pub max_evaluation_size: usize,
    /// The most evaluation jobs one account may have queued or running at once.
    pub max_jobs_per_account: usize,
    /// Days a building's meter intervals and state samples are kept (`None`: for ever). Three
    /// years by default: a heating season to calibrate on, a year to compare it with, and the
    /// time a settlement may be disputed.
    pub history_retention_days: Option<u32>,
    /// How gateways' plans are made.
    pub dispatch: gateway::DispatchSettings,
    /// What "now" is for expiry and freshness checks.
    pub clock: Clock,
    /// How much the twins' caches keep, per process.
    pub twin_cache: TwinCacheSizes,
    /// Twins' day starts are persisted in the database, and a day's warm-up starts from the
    /// latest persisted start of the same house within it (`docs/api.md`, "Persisted day starts").
    pub persist_day_starts: bool,
    /// The local time (in each DSO's market time zone) at which every congestion point of the
    /// DSO gets its summed D-Prognosis for the next local day over UFTP (`None`: no day-ahead
    /// run; D-Prognoses go out with offers, or on `POST .../d-prognoses`).
    pub day_ahead_at: Option<chrono::NaiveTime>,
}

impl Default for ServiceSettings {
    fn default() -> Self {
        Self {
            twin: TwinSettings::default(),
            pricing: Pricing::default(),
            offers: OfferSettings::default(),
            offer_validity_minutes: 60,
            dispatch_lead_minutes: 15,
            jobs: JobSettings::default(),
            admission: AdmissionSettings::default(),
            max_buildings_per_point: 1000,
            point_batch_buildings: 32,
            max_evaluation_size: 10_000 * 91 * 2,
            max_jobs_per_account: 4,
            history_retention_days: Some(3 * 365 + 1),
            dispatch: gateway::DispatchSettings::default(),
            clock: Clock::system(),
            twin_cache: TwinCacheSizes::default(),
            persist_day_starts: true,
            day_ahead_at: None,
        }
    }
}

/// Everything the use cases need, cheap to clone.
#[derive(Clone)]
pub struct Services {
    /// The records, work items and UFTP log, behind the store's traits.
    pub db: Arc<dyn Database>,
    /// Wakes an idle evaluation worker of this process when a job is queued or a portfolio
    /// split (here, or on another replica: [`crate::workers`] passes the database's notices on).
    pub evaluation_wake: Arc<tokio::sync::Notify>,
    /// Wakes the holders of portfolio jobs of this process when a shard ended (here or on
    /// another replica).
    pub shards_changed: Arc<tokio::sync::Notify>,
    /// Wakes the day-ahead run when a participant changed (a DSO bound to new points makes them
    /// due at once).
    pub participants_changed: Arc<tokio::sync::Notify>,
    /// Marked when meter intervals or a DSO's settlement contract change: wakes this process's
    /// Metering scan (`crate::uftp::metering`) and its D-prognosis accuracy gauges (each
    /// `subscribe`s).
    pub history_changed: Arc<tokio::sync::watch::Sender<()>>,
    pub data: Arc<Dataset>,
    pub controllers: Arc<Controllers>,
    pub settings: ServiceSettings,
    /// Twins' warmed-up start states and baseline runs, per process (`crate::flex::twin::TwinCache`).
    pub twin_cache: Arc<TwinCache>,
    /// Each house's candidate options for a request, per process (`crate::flex::offers::OptionCache`).
    pub option_cache: Arc<crate::flex::offers::OptionCache>,
    /// Signs and checks short-lived links (the installation's key, from the database).
    pub link_key: Arc<LinkKey>,
    /// How much simulation runs at once, per process and per account.
    pub admission: Arc<Admission>,
    /// Which houses of an order follow, as of a control step, per order (`delivery::Following`).
    pub following: Arc<delivery::FollowingCache>,
}

fn new_id() -> String {
    uuid::Uuid::new_v4().to_string()
}

fn now_text() -> String {
    chrono::Utc::now().to_rfc3339_opts(chrono::SecondsFormat::Millis, true)
}

/// A page of a listing: `limit` (default `default`, at most `max`) and `offset` (default 0).
fn page(
    limit: Option<i64>,
    offset: Option<i64>,
    default: i64,
    max: i64,
) -> ServiceResult<(i64, i64)> {
    let (limit, offset) = (limit.unwrap_or(default), offset.unwrap_or(0));
    if !(1..=max).contains(&limit) {
        return Err(ServiceError::invalid(
            "limit",
            format!("`limit` must be 1..{max}"),
        ));
    }
    if offset < 0 {
        return Err(ServiceError::invalid(
            "offset",
            "`offset` must not be negative",
        ));
    }
    Ok((limit, offset))
}

/// What a building's twins on one day read from the store: the house, the signals and weather
/// submitted for the days they simulate, and the measurement they start from (with the sentence
/// saying so).
struct DayInputs {
    building: Building,
    day: IspDay,
    params: heatflex_house::HouseParams,
    submitted: Vec<SubmittedSignals>,
    weather: weather::DayWeather,
    measurement: Option<Measurement>,
    twin_start: String,
    /// The building's persisted day starts within the warm-up before the day (and the day's).
    stored_starts: Vec<crate::store::StoredDayState>,
    /// The day starts warmed up here, to be persisted ([`Services::persist_day_starts`]).
    fresh_starts: FreshStarts,
}

/// Day starts warmed up on a blocking thread, handed back to be persisted.
type FreshStarts = Arc<std::sync::Mutex<Vec<crate::store::StoredDayState>>>;

/// What buildings of one day share, read once for all of them: a bidding zone's submitted
/// signals and a weather location's submitted weather (a congestion point's hundreds of
/// buildings mostly share both).
#[derive(Default)]
struct SharedDayInputs {
    signals: std::collections::HashMap<String, Vec<crate::domain::signals::SubmittedSignals>>,
    weather: std::collections::HashMap<String, weather::DayWeather>,
}

impl Services {
    async fn day_inputs(
        &self,
        owner: &crate::domain::Owner,
        building: &Building,
        day: IspDay,
    ) -> ServiceResult<DayInputs> {
        let mut inputs = self.day_inputs_of(owner, &[building], day).await?;
        Ok(inputs.remove(0))
    }

    /// The day inputs of each of `buildings` (in order): what they share read once, their start
    /// measurements and persisted day starts in one query each for all of them (a point's
    /// hundreds of buildings would otherwise wait on hundreds of round trips).
    async fn day_inputs_of(
        &self,
        owner: &crate::domain::Owner,
        buildings: &[&Building],
        day: IspDay,
    ) -> ServiceResult<Vec<DayInputs>> {
        let mut shared = SharedDayInputs::default();
        let starts = self.start_measurements(owner, buildings, &day).await?;
        let mut stored = if self.settings.persist_day_starts {
            let warmup_s = self.settings.twin.warmup_days * 86_400;
            let ids: Vec<&str> = buildings.iter().map(|b| b.id.as_str()).collect();
            self.db
                .day_states_of(owner, &ids, (day.start_s - warmup_s, day.start_s))
                .await?
        } else {
            std::collections::HashMap::new()
        };
        let mut inputs = Vec::with_capacity(buildings.len());
        for (building, (measurement, twin_start)) in buildings.iter().zip(starts) {
            let (submitted, weather) = self
                .shared_inputs(owner, building, day, &mut shared)
                .await?;
            inputs.push(DayInputs {
                building: (*building).clone(),
                day,
                params: building.house().map_err(ServiceError::internal)?,
                submitted,
                weather,
                measurement,
                twin_start,
                stored_starts: stored.remove(&building.id).unwrap_or_default(),
                fresh_starts: FreshStarts::default(),
            });
        }
        Ok(inputs)
    }

    /// A building's zone's submitted signals and its location's submitted weather, each read
    /// once per `shared`.
    async fn shared_inputs(
        &self,
        owner: &crate::domain::Owner,
        building: &Building,
        day: IspDay,
        shared: &mut SharedDayInputs,
    ) -> ServiceResult<(Vec<SubmittedSignals>, weather::DayWeather)> {
        let submitted = match shared.signals.get(&building.bidding_zone) {
            Some(s) => s.clone(),
            None => {
                let s = self.submitted_for(owner, building, &day).await?;
                shared
                    .signals
                    .insert(building.bidding_zone.clone(), s.clone());
                s
            }
        };
        let weather = match shared.weather.get(&building.weather_location) {
            Some(w) => w.clone(),
            None => {
                let w = self.weather_for(owner, building, &day).await?;
                shared
                    .weather
                    .insert(building.weather_location.clone(), w.clone());
                w
            }
        };
        Ok((submitted, weather))
    }

    /// Persists the day starts `fresh` warmed up, in one transaction (the first writer of a key
    /// wins: a replica that warmed up the same start meanwhile keeps its own until its cache
    /// lets it go, and both computed it from the same inputs). A failure to persist is logged:
    /// the answer stands.
    async fn persist_day_starts(&self, owner: &crate::domain::Owner, fresh: &[FreshStarts]) {
        let states: Vec<_> = fresh
            .iter()
            .flat_map(|f| std::mem::take(&mut *f.lock().unwrap_or_else(|e| e.into_inner())))
            .collect();
        if !self.settings.persist_day_starts || states.is_empty() {
            return;
        }
        if let Err(e) = self.db.put_day_states(owner, &states).await {
            tracing::warn!(error = %e, states = states.len(), "twins' day starts were not persisted");
        }
    }
}

impl DayInputs {
    /// The key of a twin's warm start with `policy`: everything the warm-up reads (see
    /// `TwinCache`), by content (building parameters, the measurement's id, digests of the
    /// submitted signals and weather, the location's coordinates), so that each replica's cache is right without telling the others
    /// when a record changes.
    fn key(&self, policy: &str, settings: &TwinSettings) -> String {
        use crate::flex::twin::digest;
        let signals: Vec<String> = self
            .submitted
            .iter()
            .map(|s| {
                format!(
                    "{}/{}/{}/{}",
                    s.zone,
                    s.date,
                    digest(&s.price_sek_per_kwh),
                    s.co2_g_per_kwh
                        .as_deref()
                        .map_or_else(|| "-".into(), digest)
                )
            })
            .collect();
        let weather: Vec<String> = self
            .weather
            .submitted
            .iter()
            .map(|w| {
                let h = &w.hours;
                let split = match (&h.dni_w_m2, &h.dhi_w_m2) {
                    (Some(dni), Some(dhi)) => format!("{}/{}", digest(dni), digest(dhi)),
                    _ => "-".into(),
                };
                format!(
                    "{}/{}/{}/{}/{split}",
                    w.date,
                    w.kind.as_str(),
                    digest(&h.outdoor_c),
                    digest(&h.ghi_w_m2)
                )
            })
            .collect();
        let day = &self.day;
        format!(
            "{}|{}|{}|{}|{}|{}|{}|{}|{}",
            self.building.id,
            self.house(policy),
            weather.join(","),
            day.start_s,
            day.end_s,
            day.shift_days,
            self.measurement.as_ref().map_or("-", |m| m.id.as_str()),
            signals.join(","),
            settings.warmup_days,
        )
    }

    /// The house as `policy`'s twin simulates it: parameters, bidding zone, weather location
    /// and policy. A persisted start must share it to be warmed up from ([`Self::key`] has it
    /// too).
    fn house(&self, policy: &str) -> String {
        let (building, location) = (&self.building, &self.weather.location);
        format!(
            "{:?}|{}|{}@{},{},{}|{}",
            building.parameters,
            building.bidding_zone,
            location.name,
            location.latitude_deg,
            location.longitude_deg,
            location.time_zone,
            policy
        )
    }

    /// The digest of [`DayInputs::house`]: what a persisted start is of.
    fn house_digest(&self, policy: &str) -> String {
        crate::flex::twin::text_digest(&self.house(policy))
    }

    /// What names this building's continued starts ([`crate::flex::twin::continuation_digest`]):
    /// the building and the house as simulated (its `house_digest`). Buildings of the same house
    /// must not share a name: a stored state is one building's row.
    fn lineage(&self, house_digest: &str) -> String {
        crate::flex::twin::text_digest(&format!("{}|{house_digest}", self.building.id))
    }

    /// Keeps the end of this day's run without requests to be persisted as a start of the next
    /// day ([`crate::flex::twin::Twin::day_runs_together`]), under its name.
    fn keep_day_end(&self, policy: &str, end: crate::flex::twin::DayEnd) {
        let mut fresh = self.fresh_starts.lock().unwrap_or_else(|e| e.into_inner());
        fresh.push(crate::store::StoredDayState {
            key_digest: end.name,
            house_digest: self.house_digest(policy),
            building_id: self.building.id.clone(),
            day_start_s: self.day.end_s,
            local_date: self.day.date.succ_opt().unwrap_or(self.day.date),
            measurement_id: self.measurement.as_ref().map(|m| m.id.clone()),
            state: end.state,
        });
    }

    /// The persisted starts this day's twin may begin from: the day's own (same key digest),
    /// else the latest of the same house within the warm-up whose state holds this day's
    /// measurement, or is older than it (a state that missed a measurement taken after it is
    /// warmed up on and the measurement put in; one that missed an earlier one is not used).
    fn stored_starts(
        &self,
        (key_digest, house_digest): (&str, &str),
    ) -> crate::flex::twin::StoredStarts<'_> {
        let exact = self
            .stored_starts
            .iter()
            .find(|s| s.key_digest == key_digest)
            .map(|s| s.state.as_slice());
        let earlier = self
            .stored_starts
            .iter()
            .filter(|s| s.house_digest == house_digest && s.day_start_s < self.day.start_s)
            .find(|s| match &self.measurement {
                Some(m) => {
                    s.measurement_id.as_deref() == Some(m.id.as_str())
                        || self.day.sim_s_of(m.measured_at) >= s.day_start_s
                }
                None => true,
            })
            .map(|s| s.state.as_slice());
        let at_day_start = self
            .stored_starts
            .iter()
            .filter(|s| {
                s.house_digest == house_digest
                    && s.day_start_s == self.day.start_s
                    && s.key_digest != key_digest
            })
            .map(|s| (s.key_digest.as_str(), s.state.as_slice()))
            .collect();
        crate::flex::twin::StoredStarts {
            exact,
            earlier,
            at_day_start,
        }
    }

    /// The day's signals and weather (reference data with the submitted days over it) and their
    /// sources.
    fn signals(
        &self,
        data: &Dataset,
        settings: &TwinSettings,
    ) -> (DayOutside, crate::domain::records::SignalSources) {
        let (signals, mut sources) = crate::flex::signals::day_signals(
            data,
            &self.day,
            settings,
            &self.building.bidding_zone,
            &self.submitted,
        );
        let (weather, weather_source) = crate::flex::signals::day_weather(
            data,
            &self.day,
            settings,
            &self.weather.location,
            &self.weather.submitted,
        );
        sources.weather = weather_source;
        (DayOutside { signals, weather }, sources)
    }

    /// The twin of `policy` on this day under `signals`: its warm start from `cache`, or warmed
    /// up and kept there. [`DayInputs::twins`] for one.
    fn twin<'a>(
        &'a self,
        policy: &str,
        outside: &'a DayOutside,
        with: (&'a Dataset, &'a Controllers),
        cache: &'a TwinCache,
        settings: &TwinSettings,
    ) -> anyhow::Result<crate::flex::twin::Twin<'a>> {
        Ok(Self::twins(&[(self, policy, outside)], with, cache, settings)?.remove(0))
    }

    /// The twin of each (day inputs, policy, signals): from `cache` or the persisted starts, or
    /// warmed up, those together ([`crate::flex::twin::Twin::warm_ups_stored`]); each start
    /// warmed up here is kept to be persisted.
    fn twins<'a>(
        items: &[(&'a Self, &str, &'a DayOutside)],
        (data, controllers): (&'a Dataset, &'a Controllers),
        cache: &'a TwinCache,
        settings: &TwinSettings,
    ) -> anyhow::Result<Vec<crate::flex::twin::Twin<'a>>> {
        let mut digests = Vec::with_capacity(items.len());
        let starts = items
            .iter()
            .map(|&(inputs, policy, outside)| {
                let key = inputs.key(policy, settings);
                let key_digest = crate::flex::twin::text_digest(&key);
                let house_digest = inputs.house_digest(policy);
                let start = crate::flex::twin::StoredStart {
                    inputs: crate::flex::twin::TwinInputs {
                        data,
                        signals: &outside.signals,
                        weather: &outside.weather,
                        controllers,
                        measurement: inputs.measurement.as_ref(),
                    },
                    params: inputs.params,
                    controller: policy.to_owned(),
                    day: inputs.day,
                    key,
                    lineage: inputs.lineage(&house_digest),
                    stored: inputs.stored_starts((&key_digest, &house_digest)),
                };
                digests.push((key_digest, house_digest));
                start
            })
            .collect();
        let twins = crate::flex::twin::Twin::warm_ups_stored(starts, settings, cache)?;
        Ok(twins
            .into_iter()
            .zip(items)
            .zip(digests)
            .map(
                |(((twin, fresh), (inputs, _, _)), (key_digest, house_digest))| {
                    if let Some(state) = fresh {
                        let mut fresh = inputs
                            .fresh_starts
                            .lock()
                            .unwrap_or_else(|e| e.into_inner());
                        fresh.push(crate::store::StoredDayState {
                            key_digest,
                            house_digest,
                            building_id: inputs.building.id.clone(),
                            day_start_s: inputs.day.start_s,
                            local_date: inputs.day.date,
                            measurement_id: inputs.measurement.as_ref().map(|m| m.id.clone()),
                            state,
                        });
                    }
                    twin
                },
            )
            .collect())
    }
}

impl Services {
    /// The services over a store, with a fresh twin cache and admission bounds of `settings`.
    pub fn new(
        db: Arc<dyn Database>,
        data: Arc<Dataset>,
        controllers: Arc<Controllers>,
        settings: ServiceSettings,
        link_key: LinkKey,
    ) -> Self {
        Self {
            db,
            evaluation_wake: Arc::new(tokio::sync::Notify::new()),
            shards_changed: Arc::new(tokio::sync::Notify::new()),
            participants_changed: Arc::new(tokio::sync::Notify::new()),
            history_changed: Arc::new(tokio::sync::watch::Sender::new(())),
            data,
            controllers,
            admission: Arc::new(Admission::new(settings.admission)),
            twin_cache: Arc::new(TwinCache::with_sizes(settings.twin_cache)),
            option_cache: Arc::new(crate::flex::offers::OptionCache::with_capacity(
                settings.twin_cache.options,
            )),
            settings,
            link_key: Arc::new(link_key),
            following: Arc::default(),
        }
    }

    /// Runs CPU work (simulation, inference) off the async runtime, on one of the process's
    /// cores in `owner`'s turn ([`Admission`]).
    async fn blocking<T: Send + 'static>(
        &self,
        owner: &crate::domain::Owner,
        f: impl FnOnce() -> anyhow::Result<T> + Send + 'static,
    ) -> ServiceResult<T> {
        let core = self.admission.core(owner).await?;
        tokio::task::spawn_blocking(move || {
            let _core = core;
            f()
        })
        .await
        .map_err(ServiceError::internal)?
        .map_err(|e| ServiceError::internal(format!("{e:#}")))
    }

    /// `work` on `items` in pieces of at most `piece` items, in order, each piece on a blocking
    /// thread ([`Services::blocking`]); the results in the items' order. Every piece waits for a
    /// core of its own, so each core takes the next piece as it finishes one: houses whose runs
    /// take longer (a longer rebound) do not leave a core idle while the other works through a
    /// fixed half, and another account's work waits for one piece, not for half of these items.
    async fn in_parts<I, T>(
        &self,
        owner: &crate::domain::Owner,
        items: Vec<I>,
        piece: usize,
        work: impl Fn(Vec<I>) -> anyhow::Result<Vec<T>> + Clone + Send + 'static,
    ) -> ServiceResult<Vec<T>>
    where
        I: Send + 'static,
        T: Send + 'static,
    {
        let piece = piece.max(1);
        let mut items = items.into_iter();
        let mut running = Vec::new();
        loop {
            let part: Vec<I> = items.by_ref().take(piece).collect();
            if part.is_empty() {
                break;
            }
            let work = work.clone();
            running.push(self.blocking(owner, move || work(part)));
        }
        let mut all = Vec::new();
        for part in futures_util::future::join_all(running).await {
            all.extend(part?);
        }
        Ok(all)
    }

    /// The names of the installed flexibility (stage-3) policies.
    pub fn flex_policies(&self) -> Vec<String> {
        self.controllers.flex_policies()
    }

    /// Which controllers may run a building and answer its requests
    /// ([`Controllers::answering`]).
    pub fn answering_controllers(&self) -> Vec<String> {
        self.controllers.answering()
    }

    /// Refuses a list of controllers with an entry that is not among `allowed` or that is named
    /// twice (each is simulated once), naming the entry `field[i]`. `why` says what `allowed`
    /// holds.
    fn check_controller_list(
        list: &[String],
        allowed: &[String],
        field: &str,
        why: &str,
    ) -> ServiceResult<()> {
        if list.is_empty() {
            return Err(ServiceError::invalid(
                field,
                format!("give at least one controller, or leave `{field}` out"),
            ));
        }
        for (i, p) in list.iter().enumerate() {
            if !allowed.contains(p) {
                return Err(ServiceError::invalid(
                    format!("{field}[{i}]"),
                    format!("`{p}` {why} (available: {})", allowed.join(", ")),
                ));
            }
            if list[..i].contains(p) {
                return Err(ServiceError::invalid(
                    format!("{field}[{i}]"),
                    format!("`{p}` is named twice: each controller is simulated once"),
                ));
            }
        }
        Ok(())
    }

    /// Refuses a controller that is not installed, naming `field`.
    fn check_controller(&self, name: &str, field: &str) -> ServiceResult<()> {
        let mut known = self.controllers.available();
        known.extend(crate::controllers::MPC_CONTROLLERS.map(str::to_owned));
        if known.iter().any(|n| n == name) {
            Ok(())
        } else {
            Err(ServiceError::invalid(
                field,
                format!("unknown policy `{name}` (available: {})", known.join(", ")),
            ))
        }
    }
}
