//! A house's gateway: its registration, its telemetry (stored as state samples in the building's
//! history), the plan it runs (the building's controller on its twin, re-synchronised to the
//! latest telemetry, inside the delivery guard during an ordered option), and the statuses it
//! reports. `docs/api.md` ("Dispatch") describes the exchange.

use chrono::{DateTime, Duration, DurationRound, Utc};

use super::{ServiceError, ServiceResult, Services, new_id, now_text};
use crate::domain::dispatch::{
    self, ControlForms, DispatchPlan, GatewayRegistration, Instruction, InstructionStatus,
    ON_EXPIRY_LOCAL_CURVE, OUTDOOR_RANGE_C, OptionDispatch, TelemetrySample,
};
use crate::domain::measurement::{INDOOR_RANGE_C, MAX_CLOCK_SKEW_S, POWER_RANGE_W, TANK_RANGE_C};
use crate::domain::records::Building;
use crate::domain::{IspDay, Owner};
use crate::flex::twin::{DispatchInputs, Resync};
use crate::store::{StatusPut, TelemetryUpserted};
use heatflex_house::CompressorTimers;

/// How plans are made (documented in `docs/api.md`, "Dispatch").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DispatchSettings {
    /// Control steps a plan looks ahead: what a gateway runs on if the link is lost, until
    /// `heartbeat_timeout_s` hands control back to its own curve.
    pub lookahead_steps: usize,
    /// A gateway that has not had a plan for this long hands back to the house's own heating
    /// curve (s); EEBus LPC's failsafe allows 2–24 h, heatflex's is short: safety first.
    pub heartbeat_timeout_s: i64,
    /// A telemetry sample older than this is not taken as the house's state (s).
    pub telemetry_max_age_s: i64,
    /// The most samples one telemetry request carries.
    pub max_samples: usize,
}

impl Default for DispatchSettings {
    fn default() -> Self {
        Self {
            // One hour: four 15-minute ISPs, longer than the heartbeat timeout, so a gateway that
            // lost the link never runs out of plan before it hands back.
            lookahead_steps: 12,
            heartbeat_timeout_s: 600,
            // Three control steps: a gateway posting every minute or every 5 minutes is current;
            // an older state is the twin's business again.
            telemetry_max_age_s: 900,
            max_samples: 1000,
        }
    }
}

/// Who is calling a gateway operation: the account, and the one building a gateway token is
/// bound to (none: an account token, which reaches every building of the account).
#[derive(Debug, Clone, Copy)]
pub struct GatewayAccess<'a> {
    pub owner: &'a Owner,
    pub bound: Option<&'a str>,
}

/// A gateway's registration as sent.
#[derive(Debug, Clone, PartialEq)]
pub struct NewRegistration {
    pub accepts: ControlForms,
    pub min_on_s: i64,
    pub min_off_s: i64,
    pub comfort_min_c: f64,
    pub comfort_max_c: f64,
}

/// What a telemetry request gave: the counts and the plan to run now (none: the house runs its
/// own curve).
#[derive(Debug)]
pub struct TelemetryAnswer {
    pub stored: TelemetryUpserted,
    pub plan: Option<DispatchPlan>,
}

/// The length of a control step.
const STEP_S: i64 = heatflex_env::period::CONTROL_STEP_S as i64;

impl Services {
    /// The building a gateway call is for: another building than a gateway token's answers as
    /// one of another account would (404).
    async fn gateway_building(
        &self,
        access: GatewayAccess<'_>,
        id: &str,
    ) -> ServiceResult<Building> {
        if access.bound.is_some_and(|b| b != id) {
            return Err(ServiceError::not_found("building", id, None));
        }
        self.building(access.owner, id, None).await
    }

    /// Registers (or replaces) what a building's gateway accepts; the registration, and whether
    /// it is new.
    pub async fn register_gateway(
        &self,
        access: GatewayAccess<'_>,
        building_id: &str,
        body: NewRegistration,
    ) -> ServiceResult<(GatewayRegistration, bool)> {
        let building = self.gateway_building(access, building_id).await?;
        let registration = GatewayRegistration {
            accepts: body.accepts,
            min_on_s: body.min_on_s,
            min_off_s: body.min_off_s,
            comfort_min_c: body.comfort_min_c,
            comfort_max_c: body.comfort_max_c,
            updated_at: now_text(),
        };
        registration
            .check()
            .map_err(|e| ServiceError::invalid(&e.field, e.detail))?;
        let new = self
            .db
            .put_gateway(access.owner, &building.id, &registration)
            .await?;
        Ok((registration, new))
    }

    /// A building's gateway registration and `true`, or what plans assume without one (every
    /// form, no timers, the building's comfort band) and `false`.
    pub async fn gateway(
        &self,
        access: GatewayAccess<'_>,
        building_id: &str,
    ) -> ServiceResult<(GatewayRegistration, bool)> {
        let building = self.gateway_building(access, building_id).await?;
        Ok(match self.db.gateway(access.owner, &building.id).await? {
            Some(r) => (r, true),
            None => (unregistered(&building), false),
        })
    }

    /// Stores a gateway's telemetry (all samples or, on a bad one, none) and answers with the plan
    /// to run now.
    pub async fn record_telemetry(
        &self,
        access: GatewayAccess<'_>,
        building_id: &str,
        samples: Vec<TelemetrySample>,
    ) -> ServiceResult<TelemetryAnswer> {
        let building = self.gateway_building(access, building_id).await?;
        let now = self.settings.clock.now();
        check_samples(&samples, now, self.settings.dispatch.max_samples)?;
        let with_ids: Vec<(String, TelemetrySample)> =
            samples.into_iter().map(|s| (new_id(), s)).collect();
        let stored = self
            .db
            .upsert_telemetry(access.owner, &building.id, &with_ids, &now_text())
            .await?;
        let plan = self.plan_for(access.owner, &building, now).await?;
        Ok(TelemetryAnswer { stored, plan })
    }

    /// The plan a building's gateway runs now (none: nothing to instruct, the house runs its own
    /// curve).
    pub async fn dispatch_plan(
        &self,
        access: GatewayAccess<'_>,
        building_id: &str,
    ) -> ServiceResult<Option<DispatchPlan>> {
        let building = self.gateway_building(access, building_id).await?;
        self.plan_for(access.owner, &building, self.settings.clock.now())
            .await
    }

    /// Records the status a gateway reports for one of its building's instructions.
    pub async fn report_instruction_status(
        &self,
        access: GatewayAccess<'_>,
        building_id: &str,
        instruction_id: &str,
        status: InstructionStatus,
        reason: Option<String>,
    ) -> ServiceResult<Option<InstructionStatus>> {
        let building = self.gateway_building(access, building_id).await?;
        match dispatch::parse_instruction_id(instruction_id) {
            Some((b, _)) if b == building.id => {}
            _ => {
                return Err(ServiceError::not_found("instruction", instruction_id, None));
            }
        }
        if status == InstructionStatus::Rejected && reason.as_deref().is_none_or(str::is_empty) {
            return Err(ServiceError::invalid(
                "reason",
                "a REJECTED instruction needs the reason it was rejected",
            ));
        }
        if reason.as_ref().is_some_and(|r| r.chars().count() > 500) {
            return Err(ServiceError::invalid(
                "reason",
                "a reason is at most 500 characters",
            ));
        }
        match self
            .db
            .put_instruction_status(
                access.owner,
                &building.id,
                instruction_id,
                status,
                reason.as_deref(),
            )
            .await?
        {
            StatusPut::Stored { previous } => Ok(previous),
            StatusPut::Refused { current } => Err(ServiceError::conflict(
                Some("status"),
                format!("instruction {instruction_id} is {current}: {status} cannot follow it"),
            )),
        }
    }

    /// The plan of `building` at `now`: an ordered option whose run covers the coming steps, else
    /// the building's learned policy over the day, else none (a building on `rbc` runs its own
    /// curve outside orders).
    async fn plan_for(
        &self,
        owner: &Owner,
        building: &Building,
        now: DateTime<Utc>,
    ) -> ServiceResult<Option<DispatchPlan>> {
        let settings = self.settings.dispatch;
        let step_start = now
            .duration_trunc(Duration::seconds(STEP_S))
            .map_err(ServiceError::internal)?;
        let lookahead_end =
            step_start + Duration::seconds(STEP_S * settings.lookahead_steps as i64);
        let ordered = self
            .db
            .dispatch_between(owner, &building.id, step_start, lookahead_end)
            .await?;
        let policy = self.policy_of(building)?;
        let (day, what) = match ordered.into_iter().next() {
            Some((order_id, d)) => {
                let d = self.redispatched_house(owner, &order_id, d, now).await?;
                (dispatch_day(&d)?, Planned::Order(order_id, Box::new(d)))
            }
            None if policy == "rbc" => return Ok(None),
            None => {
                let tz = crate::domain::time::parse_time_zone(&building.time_zone)
                    .ok_or_else(|| ServiceError::internal(anyhow::anyhow!("time zone")))?;
                let date = now.with_timezone(&tz).date_naive();
                let day = IspDay::new(date, tz, 900).ok_or_else(|| {
                    ServiceError::internal(anyhow::anyhow!("no local midnight on {date}"))
                })?;
                (day, Planned::Policy(policy))
            }
        };
        let day_start = day.instant_of(day.start_s);
        let step_of = |t: DateTime<Utc>| ((t - day_start).num_seconds()).div_euclid(STEP_S);
        let first = step_of(step_start).max(0) as usize;
        let end_s = match &what {
            Planned::Order(_, d) => day.sim_s_of(d.ends_at),
            Planned::Policy(_) => day.end_s,
        };
        let horizon_steps = ((end_s - day.start_s) / STEP_S) as usize;
        let last = (first + settings.lookahead_steps).min(horizon_steps);
        // From the option's start for an order (before it a house on `rbc` runs its own curve),
        // from now for a policy's day.
        let from = match &what {
            Planned::Order(_, d) => first.max(step_of(d.starts_at).max(0) as usize),
            Planned::Policy(_) => first,
        };
        if from >= last {
            return Ok(None);
        }
        let registration = self
            .db
            .gateway(owner, &building.id)
            .await?
            .unwrap_or_else(|| unregistered(building));
        let (sample, resync) = self
            .resync_point(
                owner,
                building,
                (day_start, now),
                first,
                registration.timers(),
            )
            .await?;
        let (steps, full_power_w) = self
            .planned_run(
                owner,
                building,
                day,
                &what,
                end_s,
                (resync, registration.timers()),
                from..last,
            )
            .await?;
        let accepts = registration.accepts;
        let first_id = dispatch::instruction_id(&building.id, day_start);
        let last_id = dispatch::instruction_id(&building.id, lookahead_end);
        let statuses = self
            .db
            .instruction_statuses(owner, &building.id, &first_id, &last_id)
            .await?;
        let instructions: Vec<Instruction> = steps
            .iter()
            .map(|s| {
                let at = day_start + Duration::seconds(s.step as i64 * STEP_S);
                let id = dispatch::instruction_id(&building.id, at);
                let power = s.expected_power_w;
                Instruction {
                    status: statuses
                        .iter()
                        .find(|(i, _, _)| *i == id)
                        .map(|(_, st, _)| *st),
                    id,
                    execution_time: at,
                    duration_s: STEP_S,
                    curve_offset_steps: accepts.curve_offset.then(|| s.action.offset_steps()),
                    supply_setpoint_c: accepts
                        .supply_setpoint
                        .then(|| (s.supply_setpoint_c * 10.0).round() / 10.0),
                    sg_ready: accepts
                        .sg_ready
                        .then(|| dispatch::sg_ready_state(s.action, power, full_power_w)),
                    power_limit_w: accepts
                        .power_limit
                        .then(|| dispatch::power_limit_w(s.action, power, full_power_w).round()),
                    pump_modulation: s.action.pump_modulation(),
                    expected_power_w: power.round(),
                    expected_indoor_c: (s.indoor_c * 100.0).round() / 100.0,
                }
            })
            .collect();
        let Some(last_instruction) = instructions.last() else {
            return Ok(None);
        };
        let served: Vec<(String, DateTime<Utc>, f64)> = instructions
            .iter()
            .map(|i| (i.id.clone(), i.execution_time, i.expected_power_w))
            .collect();
        self.db.record_served(owner, &building.id, &served).await?;
        Ok(Some(DispatchPlan {
            building_id: building.id.clone(),
            generated_at: now,
            controller: what.policy().to_owned(),
            order_id: match what {
                Planned::Order(id, _) => Some(id),
                Planned::Policy(_) => None,
            },
            resynced_to: sample.map(|s| s.measured_at),
            valid_until: last_instruction.execution_time + Duration::seconds(STEP_S),
            heartbeat_timeout_s: settings.heartbeat_timeout_s,
            on_expiry: ON_EXPIRY_LOCAL_CURVE,
            instructions,
        }))
    }
}

impl Services {
    /// The dispatch of one house of an order, re-planned for the order's houses that do not
    /// follow ([`Services::redispatched`]).
    async fn redispatched_house(
        &self,
        owner: &Owner,
        order_id: &str,
        d: OptionDispatch,
        now: DateTime<Utc>,
    ) -> ServiceResult<OptionDispatch> {
        let day = dispatch_day(&d)?;
        let step = (now - day.instant_of(day.start_s))
            .num_seconds()
            .div_euclid(STEP_S);
        // Every house following (the common case, known once per step): nothing to re-plan.
        if self.following.all_follow(order_id, step) {
            return Ok(d);
        }
        let houses = self.db.order_dispatches(owner, order_id).await?;
        if houses.len() < 2 {
            return Ok(d);
        }
        Ok(self
            .redispatched(owner, order_id, houses, now)
            .await?
            .into_iter()
            .find(|h| h.building_id == d.building_id)
            .unwrap_or(d))
    }
}

/// What plans assume of a building without a gateway registration: every form, no timers, the
/// building's comfort band.
fn unregistered(building: &Building) -> GatewayRegistration {
    GatewayRegistration {
        accepts: ControlForms {
            curve_offset: true,
            supply_setpoint: true,
            sg_ready: true,
            power_limit: true,
        },
        min_on_s: 0,
        min_off_s: 0,
        comfort_min_c: building.comfort_min_c,
        comfort_max_c: building.comfort_max_c,
        updated_at: String::new(),
    }
}

impl Services {
    /// The latest telemetry sample of the day a plan may start from (at most
    /// `telemetry_max_age_s` old), and where it goes into the twin: the step boundary nearest to
    /// it, never past `current_step`. With compressor `timers`, the samples before it tell how
    /// long the compressor had been running or stopped.
    pub(super) async fn resync_point(
        &self,
        owner: &Owner,
        building: &Building,
        (day_start, now): (DateTime<Utc>, DateTime<Utc>),
        current_step: usize,
        timers: CompressorTimers,
    ) -> ServiceResult<(Option<TelemetrySample>, Option<Resync>)> {
        let max_age = self.settings.dispatch.telemetry_max_age_s;
        let full_power_w =
            crate::flex::offers::full_power_w(&building.house().map_err(ServiceError::internal)?);
        let sample = self
            .db
            .latest_telemetry(owner, &building.id, now)
            .await?
            .filter(|s| {
                (now - s.measured_at).num_seconds() <= max_age && s.measured_at >= day_start
            });
        let running =
            |s: &TelemetrySample| s.power_w > dispatch::COMPRESSOR_OFF_SHARE * full_power_w;
        let Some(s) = sample else {
            return Ok((None, None));
        };
        // A gateway's power says whether the compressor runs; a measurement of the measurements
        // endpoint without one leaves the twin's state.
        let compressor_on = (s.mode != crate::domain::dispatch::GatewayMode::Local
            || s.power_w > 0.0)
            .then(|| running(&s));
        let longest_timer = timers.min_on_s.max(timers.min_off_s);
        let compressor_in_state_s = match compressor_on {
            Some(on) if longest_timer > 0.0 => {
                let window = Duration::seconds(longest_timer.ceil() as i64);
                let before = self
                    .db
                    .telemetry_between(owner, &building.id, s.measured_at - window, s.measured_at)
                    .await?;
                // Since the earliest sample of the present run or stop; the whole window when
                // nothing in it differs (the timers allow a switch either way).
                let since = before
                    .iter()
                    .rev()
                    .take_while(|b| running(b) == on)
                    .last()
                    .map(|b| b.measured_at);
                Some(match (since, before.iter().any(|b| running(b) != on)) {
                    (_, false) => f64::INFINITY,
                    (Some(t), true) => (s.measured_at - t).num_seconds() as f64,
                    (None, true) => 0.0,
                })
            }
            _ => None,
        };
        let resync = Resync {
            step: ((((s.measured_at - day_start).num_milliseconds() as f64)
                / (STEP_S as f64 * 1000.0))
                .round() as usize)
                .min(current_step),
            indoor_c: s.indoor_c,
            tank_c: s.tank_c,
            compressor_on,
            compressor_in_state_s,
        };
        Ok((Some(s), Some(resync)))
    }

    /// The control steps `record` of what `planned` runs on the building's twin of `day` until
    /// `end_s`, from the measured state `resync` and with the house's compressor `timers` (CPU
    /// work, off the runtime), and the compressor's full-speed power (W).
    #[allow(clippy::too_many_arguments)]
    pub(super) async fn planned_run(
        &self,
        owner: &Owner,
        building: &Building,
        day: IspDay,
        planned: &Planned,
        end_s: i64,
        (resync, timers): (Option<Resync>, CompressorTimers),
        record: std::ops::Range<usize>,
    ) -> ServiceResult<(Vec<crate::flex::twin::DispatchStep>, f64)> {
        let inputs = self.day_inputs(owner, building, day).await?;
        let (data, controllers) = (self.data.clone(), self.controllers.clone());
        let twin_cache = std::sync::Arc::clone(&self.twin_cache);
        let twin_settings = self.settings.twin;
        let planned = planned.clone();
        let fresh = std::sync::Arc::clone(&inputs.fresh_starts);
        let answer = self
            .blocking(owner, move || {
                let (outside, _) = inputs.signals(&data, &twin_settings);
                let with = (data.as_ref(), controllers.as_ref());
                let twin = inputs.twin(
                    planned.policy(),
                    &outside,
                    with,
                    &twin_cache,
                    &twin_settings,
                )?;
                let run = match &planned {
                    Planned::Order(_, d) => DispatchInputs {
                        guard: d.guard.as_ref(),
                        congested: &d.congested,
                        forecast_kwh: Some(&d.forecast_kwh),
                        timers,
                    },
                    Planned::Policy(_) => DispatchInputs {
                        timers,
                        ..DispatchInputs::default()
                    },
                };
                let steps = twin.dispatch_run(end_s, &run, resync, record)?;
                Ok((steps, crate::flex::offers::full_power_w(&twin.params)))
            })
            .await;
        self.persist_day_starts(owner, std::slice::from_ref(&fresh))
            .await;
        answer
    }
}

/// What a plan runs: an ordered option (by order id), or the building's learned policy.
#[derive(Debug, Clone)]
pub(super) enum Planned {
    Order(String, Box<OptionDispatch>),
    Policy(String),
}

impl Planned {
    fn policy(&self) -> &str {
        match self {
            Planned::Order(_, d) => &d.policy,
            Planned::Policy(p) => p,
        }
    }
}

/// The day an ordered option's twin ran.
pub(super) fn dispatch_day(d: &OptionDispatch) -> ServiceResult<IspDay> {
    crate::domain::time::parse_time_zone(&d.time_zone)
        .and_then(|tz| IspDay::new(d.date, tz, d.isp_s))
        .ok_or_else(|| {
            ServiceError::internal(anyhow::anyhow!(
                "the dispatch of building {} names no day ({} in {})",
                d.building_id,
                d.date,
                d.time_zone
            ))
        })
}

/// Checks a batch of telemetry: 1..`max` samples, each in range and not from the future, no
/// instant twice; a 422 names the sample and field (`samples[3].tank_c`).
fn check_samples(samples: &[TelemetrySample], now: DateTime<Utc>, max: usize) -> ServiceResult<()> {
    if samples.is_empty() || samples.len() > max {
        return Err(ServiceError::invalid(
            "samples",
            format!(
                "a telemetry request carries 1..{max} samples, not {}",
                samples.len()
            ),
        ));
    }
    let within = |i: usize, field: &str, v: f64, (lo, hi): (f64, f64), unit: &str| {
        if v.is_finite() && (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(ServiceError::invalid(
                format!("samples[{i}].{field}"),
                format!("{v} {unit} is outside {lo}..{hi} {unit}"),
            ))
        }
    };
    let mut seen = std::collections::HashSet::new();
    for (i, s) in samples.iter().enumerate() {
        if (s.measured_at - now).num_seconds() > MAX_CLOCK_SKEW_S {
            return Err(ServiceError::invalid(
                format!("samples[{i}].measured_at"),
                format!("{} lies in the future", s.measured_at.to_rfc3339()),
            ));
        }
        if !seen.insert(s.measured_at) {
            return Err(ServiceError::invalid(
                format!("samples[{i}].measured_at"),
                format!("{} is in the request twice", s.measured_at.to_rfc3339()),
            ));
        }
        within(i, "indoor_c", s.indoor_c, INDOOR_RANGE_C, "°C")?;
        within(i, "tank_c", s.tank_c, TANK_RANGE_C, "°C")?;
        within(i, "power_w", s.power_w, POWER_RANGE_W, "W")?;
        if let Some(o) = s.outdoor_c {
            within(i, "outdoor_c", o, OUTDOOR_RANGE_C, "°C")?;
        }
        if let Some(a) = &s.applied {
            if let Some(o) = a.curve_offset_steps
                && !(-3..=3).contains(&o)
            {
                return Err(ServiceError::invalid(
                    format!("samples[{i}].applied.curve_offset_steps"),
                    format!("{o} is outside −3..3 steps"),
                ));
            }
            if let Some(p) = a.power_limit_w {
                within(i, "applied.power_limit_w", p, POWER_RANGE_W, "W")?;
            }
            if let Some(t) = a.supply_setpoint_c {
                within(i, "applied.supply_setpoint_c", t, TANK_RANGE_C, "°C")?;
            }
        }
    }
    Ok(())
}
