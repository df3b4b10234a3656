//! Dispatch to a real house: what an offered option asks of each building (frozen when the offer
//! is made), what a house's gateway accepts, the telemetry it sends, and the instructions it gets
//! back, one per 5-minute control step. The mapping from the twin's action to the forms a device
//! takes (SG Ready, a power limit) is here, with its constants; `docs/api.md` describes it.

use std::fmt;

use chrono::{DateTime, Utc};
use heatflex_env::flex::CongestedPtu;
use heatflex_env::{Action, GuardSettings};
use serde::{Deserialize, Serialize};

/// The delivery guard of a run: its settings and, per requested ISP (numbered from the day's
/// first ISP, as the congested ones), the range of electric energy it keeps (kWh); per available
/// ISP it keeps too (the request's bounds on the ISPs the option changes around the requested
/// ones), the same, while the house stays in the household's whole band.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GuardPlan {
    pub settings: GuardSettings,
    pub targets: Vec<CongestedPtu>,
    pub available: Vec<CongestedPtu>,
    pub household_band_c: (f64, f64),
}

/// How one building runs one offered option, as its twin ran it when the offer was made: the
/// controller, the guard, the request as the controller saw it and the D-prognosis it was measured
/// against. An ordered option is dispatched from this, so the house is asked to do what was
/// offered.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptionDispatch {
    pub building_id: String,
    /// The local day the option's twin ran (its ISPs count from this day's first).
    pub date: chrono::NaiveDate,
    pub time_zone: String,
    pub isp_s: i64,
    pub policy: String,
    /// `None`: the policy alone, without the delivery guard.
    pub guard: Option<GuardPlan>,
    /// The requested ISPs as the controller saw them (energy bounds, kWh).
    pub congested: Vec<CongestedPtu>,
    /// The energy per ISP from the day's start the controller was measured against (kWh).
    pub forecast_kwh: Vec<f64>,
    /// From when the option changes what the house does (its pre-heating's or first requested
    /// ISP's start), and until when its run went on (the rebound's end).
    pub starts_at: DateTime<Utc>,
    pub ends_at: DateTime<Utc>,
}

/// What a house's gateway reports it is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum GatewayMode {
    /// Running heatflex's instructions.
    Following,
    /// Running its own heating curve.
    Local,
    /// The household took over (a setpoint changed at the heat pump or in its app).
    UserOverride,
    /// The heat pump or the gateway reports a fault.
    Fault,
}

impl GatewayMode {
    pub const ALL: [GatewayMode; 4] = [
        GatewayMode::Following,
        GatewayMode::Local,
        GatewayMode::UserOverride,
        GatewayMode::Fault,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            GatewayMode::Following => "FOLLOWING",
            GatewayMode::Local => "LOCAL",
            GatewayMode::UserOverride => "USER_OVERRIDE",
            GatewayMode::Fault => "FAULT",
        }
    }

    pub fn parse(text: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.as_str() == text)
    }
}

/// SG Ready's four operating states (Bundesverband Wärmepumpe's label; two relay contacts).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum SgReady {
    /// State 1 (1:0): the utility's block, compressor off (at most 2 h at a time by the label).
    Blocked,
    /// State 2 (0:0): normal operation on the heat pump's own curve.
    Normal,
    /// State 3 (0:1): switch-on recommendation, setpoints raised by the device's own amount.
    Boost,
    /// State 4 (1:1): definite switch-on command, the compressor at full speed.
    ForcedOn,
}

/// Below this share of the compressor's full-speed power a step counts as "compressor off" for
/// the SG Ready mapping: the twin's compressor cycles within a 5-minute step at its minimum speed,
/// and a mean under 5 % of full speed is its standby and pump draw.
pub const COMPRESSOR_OFF_SHARE: f64 = 0.05;

/// Added to a step's expected power to make its power limit (W): the 5-minute mean of a real
/// compressor's draw wanders by a few hundred watts around the twin's (defrost, the PI loop), and a
/// limit exactly at the expectation would cut the house below its plan.
pub const POWER_LIMIT_HEADROOM_W: f64 = 300.0;

/// Above this share of the full-speed power a step is unlimited (its limit is the full-speed
/// power): a cap so close to the nameplate limits nothing.
pub const UNLIMITED_SHARE: f64 = 0.95;

/// The SG Ready state that does what the twin's action does: the lowest curve offset with the
/// compressor off is a block, the highest offset forces the compressor on, a raised curve is a
/// recommendation to run, anything else is normal operation. `expected_power_w` is the twin's mean
/// over the step and `full_power_w` the compressor's full-speed draw.
pub fn sg_ready_state(action: Action, expected_power_w: f64, full_power_w: f64) -> SgReady {
    let offset = action.offset_steps();
    if offset <= -3 && expected_power_w < COMPRESSOR_OFF_SHARE * full_power_w {
        SgReady::Blocked
    } else if offset >= 3 {
        SgReady::ForcedOn
    } else if offset >= 1 {
        SgReady::Boost
    } else {
        SgReady::Normal
    }
}

/// The electric power limit that holds the house to the twin's step (W): the expected power plus
/// [`POWER_LIMIT_HEADROOM_W`], 0 while the compressor is held off, the full-speed power (no limit)
/// when the step runs near full speed. A limit cannot raise consumption: steps that heat harder
/// than the curve need another form.
pub fn power_limit_w(action: Action, expected_power_w: f64, full_power_w: f64) -> f64 {
    if sg_ready_state(action, expected_power_w, full_power_w) == SgReady::Blocked {
        0.0
    } else if expected_power_w >= UNLIMITED_SHARE * full_power_w {
        full_power_w
    } else {
        (expected_power_w + POWER_LIMIT_HEADROOM_W).min(full_power_w)
    }
}

/// The forms of control a gateway says its heat pump accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct ControlForms {
    /// Heating-curve offset in steps (−3..+3, one step = the house's `curve_offset_step_k`).
    pub curve_offset: bool,
    /// An absolute supply-temperature setpoint (°C).
    pub supply_setpoint: bool,
    pub sg_ready: bool,
    /// An electric power limit (W).
    pub power_limit: bool,
}

/// What a building's gateway registered: the forms its heat pump accepts, the compressor's
/// timers, and the comfort band the device itself enforces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct GatewayRegistration {
    pub accepts: ControlForms,
    /// The compressor's minimum run time once started (s).
    pub min_on_s: i64,
    /// The compressor's minimum standstill once stopped (s).
    pub min_off_s: i64,
    /// The band the device keeps whatever it is told (°C): outside it, it runs its own curve.
    pub comfort_min_c: f64,
    pub comfort_max_c: f64,
    pub updated_at: String,
}

/// Longest a compressor timer may be (s): a timer over two hours would leave nothing to plan.
pub const MAX_TIMER_S: i64 = 7200;

/// A field of a registration or a telemetry sample that is not acceptable.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{detail}")]
pub struct DispatchError {
    pub field: String,
    pub detail: String,
}

impl DispatchError {
    pub fn new(field: impl Into<String>, detail: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            detail: detail.into(),
        }
    }
}

impl GatewayRegistration {
    /// The compressor timers a plan's twin keeps.
    pub fn timers(&self) -> heatflex_house::CompressorTimers {
        heatflex_house::CompressorTimers {
            min_on_s: self.min_on_s as f64,
            min_off_s: self.min_off_s as f64,
        }
    }

    /// Checks a registration: at least one form, timers within 0..[`MAX_TIMER_S`], and a band
    /// of at least 1 K within the measurement's indoor range.
    pub fn check(&self) -> Result<(), DispatchError> {
        let a = self.accepts;
        if !(a.curve_offset || a.supply_setpoint || a.sg_ready || a.power_limit) {
            return Err(DispatchError::new(
                "accepts",
                "a gateway must accept at least one of curve_offset, supply_setpoint, sg_ready \
                 and power_limit",
            ));
        }
        for (field, v) in [("min_on_s", self.min_on_s), ("min_off_s", self.min_off_s)] {
            if !(0..=MAX_TIMER_S).contains(&v) {
                return Err(DispatchError::new(
                    field,
                    format!("{v} s is outside 0..{MAX_TIMER_S} s"),
                ));
            }
        }
        let (lo, hi) = crate::domain::measurement::INDOOR_RANGE_C;
        for (field, v) in [
            ("comfort_min_c", self.comfort_min_c),
            ("comfort_max_c", self.comfort_max_c),
        ] {
            if !v.is_finite() || !(lo..=hi).contains(&v) {
                return Err(DispatchError::new(
                    field,
                    format!("{v} °C is outside {lo}..{hi} °C"),
                ));
            }
        }
        if self.comfort_max_c - self.comfort_min_c < 1.0 {
            return Err(DispatchError::new(
                "comfort_max_c",
                format!(
                    "the band {}..{} °C must be at least 1 K wide",
                    self.comfort_min_c, self.comfort_max_c
                ),
            ));
        }
        Ok(())
    }
}

/// What a house applied when it took a sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Applied {
    /// The instruction it was following, if any.
    pub instruction_id: Option<String>,
    pub curve_offset_steps: Option<i32>,
    pub supply_setpoint_c: Option<f64>,
    pub sg_ready: Option<SgReady>,
    pub power_limit_w: Option<f64>,
}

/// One telemetry sample of a gateway.
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetrySample {
    pub measured_at: DateTime<Utc>,
    pub indoor_c: f64,
    pub tank_c: f64,
    pub outdoor_c: Option<f64>,
    pub power_w: f64,
    pub mode: GatewayMode,
    pub applied: Option<Applied>,
}

/// Plausible outdoor temperatures (°C).
pub const OUTDOOR_RANGE_C: (f64, f64) = (-50.0, 45.0);

/// The state of an instruction as its gateway reports it (S2's `InstructionStatus`, the part a
/// gateway sends).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "SCREAMING_SNAKE_CASE")]
pub enum InstructionStatus {
    Accepted,
    Rejected,
    Started,
    Succeeded,
    Aborted,
}

impl InstructionStatus {
    pub const ALL: [InstructionStatus; 5] = [
        InstructionStatus::Accepted,
        InstructionStatus::Rejected,
        InstructionStatus::Started,
        InstructionStatus::Succeeded,
        InstructionStatus::Aborted,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            InstructionStatus::Accepted => "ACCEPTED",
            InstructionStatus::Rejected => "REJECTED",
            InstructionStatus::Started => "STARTED",
            InstructionStatus::Succeeded => "SUCCEEDED",
            InstructionStatus::Aborted => "ABORTED",
        }
    }

    pub fn parse(text: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.as_str() == text)
    }

    /// Whether a report of `self` may follow one of `before`: accepted or rejected first, then
    /// started, then succeeded or aborted; a report of the same status again is a retry.
    pub fn may_follow(self, before: Option<InstructionStatus>) -> bool {
        use InstructionStatus::*;
        match (before, self) {
            (None, _) => true,
            (Some(b), s) if b == s => true,
            (Some(Accepted), Started | Aborted | Succeeded) => true,
            (Some(Started), Succeeded | Aborted) => true,
            _ => false,
        }
    }
}

impl fmt::Display for InstructionStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The id of a building's instruction for the control step starting at `at`: stable while the
/// plan for that step is recomputed, so a gateway's status reports and re-polls name one step.
pub fn instruction_id(building_id: &str, at: DateTime<Utc>) -> String {
    format!("{building_id}-{}", at.format("%Y%m%dT%H%MZ"))
}

/// The building and step instant an instruction id names, if it has the shape
/// [`instruction_id`] gives.
pub fn parse_instruction_id(id: &str) -> Option<(&str, DateTime<Utc>)> {
    let (building, stamp) = id.rsplit_once('-')?;
    let at = chrono::NaiveDateTime::parse_from_str(stamp, "%Y%m%dT%H%MZ").ok()?;
    Some((building, at.and_utc()))
}

/// What a gateway does when its plan runs out or the link is lost.
pub const ON_EXPIRY_LOCAL_CURVE: &str = "LOCAL_CURVE";

/// One instruction: the control step it is for, every form of it the device accepts, and what the
/// twin expects of the house in it.
#[derive(Debug, Clone, PartialEq)]
pub struct Instruction {
    pub id: String,
    pub execution_time: DateTime<Utc>,
    pub duration_s: i64,
    pub curve_offset_steps: Option<i32>,
    pub supply_setpoint_c: Option<f64>,
    pub sg_ready: Option<SgReady>,
    pub power_limit_w: Option<f64>,
    /// The circulation pump's modulation the twin ran (0..1), for devices that take it.
    pub pump_modulation: f64,
    pub expected_power_w: f64,
    pub expected_indoor_c: f64,
    /// The last status the gateway reported for it.
    pub status: Option<InstructionStatus>,
}

/// A building's current plan: the next control steps' instructions and how long they hold.
#[derive(Debug, Clone, PartialEq)]
pub struct DispatchPlan {
    pub building_id: String,
    pub generated_at: DateTime<Utc>,
    /// The controller whose run the instructions are.
    pub controller: String,
    /// The order being delivered, if any (else the building's learned policy runs the day).
    pub order_id: Option<String>,
    /// The telemetry sample the twin was re-synchronised to, if any.
    pub resynced_to: Option<DateTime<Utc>>,
    pub valid_until: DateTime<Utc>,
    pub heartbeat_timeout_s: i64,
    pub on_expiry: &'static str,
    pub instructions: Vec<Instruction>,
}

/// Re-plans an order's houses when some do not follow (`following[i]` false): in each guarded
/// ISP from `from_index` on, a house that does not follow is taken to run its D-prognosis
/// (`forecast_kwh`) instead of keeping its guard's range, and the houses that follow share what
/// that moves the congestion point off the sum of the ranges. For a request to consume less, the
/// excess over the house's cap is taken off the others' caps in proportion to them (a cap never
/// goes below 0 kWh: what 0 cannot hold stays undelivered); for one to consume more, the shortfall
/// under its floor is added to the others' floors in proportion to how far each floor lies above
/// its own forecast. Houses without a guard, and ISPs no following house guards, are left alone.
pub fn redispatch(houses: &mut [OptionDispatch], following: &[bool], from_index: usize) {
    let forecast = |d: &OptionDispatch, index: usize| d.forecast_kwh.get(index).copied();
    let mut excess: std::collections::BTreeMap<usize, (f64, f64)> = Default::default();
    for (d, _) in houses.iter().zip(following).filter(|(_, f)| !**f) {
        let Some(guard) = &d.guard else { continue };
        for t in guard.targets.iter().filter(|t| t.index >= from_index) {
            let Some(f) = forecast(d, t.index) else {
                continue;
            };
            let e = excess.entry(t.index).or_default();
            e.0 += (f - t.max_energy_kwh).max(0.0);
            e.1 += (t.min_energy_kwh - f).max(0.0);
        }
    }
    for (index, (over_cap, under_floor)) in excess {
        let mut followers: Vec<(usize, f64)> = Vec::new();
        for (i, d) in houses.iter().enumerate().filter(|(i, _)| following[*i]) {
            if let Some(f) = forecast(d, index) {
                followers.push((i, f));
            }
        }
        fn target(d: &mut OptionDispatch, index: usize) -> Option<&mut CongestedPtu> {
            d.guard
                .as_mut()
                .and_then(|g| g.targets.iter_mut().find(|t| t.index == index))
        }
        let caps: f64 = followers
            .iter()
            .filter_map(|&(i, _)| target(&mut houses[i], index).map(|t| t.max_energy_kwh.max(0.0)))
            .sum();
        if over_cap > 0.0 && caps > 0.0 {
            let cut = over_cap.min(caps) / caps;
            for &(i, _) in &followers {
                if let Some(t) = target(&mut houses[i], index) {
                    t.max_energy_kwh = (t.max_energy_kwh.max(0.0) * (1.0 - cut)).max(0.0);
                    t.min_energy_kwh = t.min_energy_kwh.min(t.max_energy_kwh);
                }
            }
        }
        let raises: f64 = followers
            .iter()
            .filter_map(|&(i, f)| {
                target(&mut houses[i], index).map(|t| (t.min_energy_kwh - f).max(0.0))
            })
            .sum();
        if under_floor > 0.0 && raises > 0.0 {
            for &(i, f) in &followers {
                if let Some(t) = target(&mut houses[i], index) {
                    t.min_energy_kwh += under_floor * (t.min_energy_kwh - f).max(0.0) / raises;
                    t.max_energy_kwh = t.max_energy_kwh.max(t.min_energy_kwh);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn action(offset: i32, tenths: u8) -> Action {
        Action::from_offset_and_tenths(offset, tenths).unwrap()
    }

    #[test]
    fn the_twins_actions_map_to_sg_ready_states_and_power_limits() {
        let full = 4000.0;
        // The guard's hold: lowest offset, compressor off.
        assert_eq!(sg_ready_state(action(-3, 0), 20.0, full), SgReady::Blocked);
        assert_eq!(power_limit_w(action(-3, 0), 20.0, full), 0.0);
        // The lowest offset with the compressor still running (a tank far below the curve).
        assert_eq!(sg_ready_state(action(-3, 5), 900.0, full), SgReady::Normal);
        assert_eq!(power_limit_w(action(-3, 5), 900.0, full), 1200.0);
        // The rule's own offset.
        assert_eq!(sg_ready_state(action(-1, 5), 1500.0, full), SgReady::Normal);
        assert_eq!(sg_ready_state(action(1, 5), 2500.0, full), SgReady::Boost);
        assert_eq!(sg_ready_state(action(2, 5), 2500.0, full), SgReady::Boost);
        // The guard's force-on and pre-heating: highest offset.
        assert_eq!(
            sg_ready_state(action(3, 10), 3900.0, full),
            SgReady::ForcedOn
        );
        assert_eq!(power_limit_w(action(3, 10), 3900.0, full), full);
        // Close to the nameplate a limit limits nothing.
        assert_eq!(power_limit_w(action(0, 10), 3850.0, full), full);
        assert_eq!(power_limit_w(action(0, 10), 3800.0, full), full);
        assert_eq!(power_limit_w(action(0, 10), 3700.0, full), full);
        assert_eq!(power_limit_w(action(0, 10), 3000.0, full), 3300.0);
    }

    #[test]
    fn an_instruction_status_follows_its_life_cycle() {
        use InstructionStatus::*;
        assert!(Accepted.may_follow(None));
        assert!(Started.may_follow(Some(Accepted)));
        assert!(Succeeded.may_follow(Some(Started)));
        assert!(Aborted.may_follow(Some(Started)));
        assert!(Started.may_follow(Some(Started)));
        assert!(!Accepted.may_follow(Some(Succeeded)));
        assert!(!Started.may_follow(Some(Rejected)));
        assert!(!Accepted.may_follow(Some(Rejected)));
    }

    #[test]
    fn an_instruction_id_names_its_building_and_step() {
        let at: DateTime<Utc> = "2024-01-15T16:05:00Z".parse().unwrap();
        let id = instruction_id("b-42_x", at);
        assert_eq!(id, "b-42_x-20240115T1605Z");
        assert_eq!(parse_instruction_id(&id), Some(("b-42_x", at)));
        assert_eq!(parse_instruction_id("nonsense"), None);
    }

    #[test]
    fn a_registration_is_checked_field_by_field() {
        let ok = GatewayRegistration {
            accepts: ControlForms {
                sg_ready: true,
                ..ControlForms::default()
            },
            min_on_s: 600,
            min_off_s: 600,
            comfort_min_c: 19.5,
            comfort_max_c: 23.0,
            updated_at: String::new(),
        };
        assert!(ok.check().is_ok());
        let field = |r: GatewayRegistration| r.check().unwrap_err().field;
        assert_eq!(
            field(GatewayRegistration {
                accepts: ControlForms::default(),
                ..ok.clone()
            }),
            "accepts"
        );
        assert_eq!(
            field(GatewayRegistration {
                min_off_s: -1,
                ..ok.clone()
            }),
            "min_off_s"
        );
        assert_eq!(
            field(GatewayRegistration {
                comfort_max_c: 20.0,
                ..ok.clone()
            }),
            "comfort_max_c"
        );
        assert_eq!(
            field(GatewayRegistration {
                comfort_min_c: f64::NAN,
                ..ok
            }),
            "comfort_min_c"
        );
    }

    fn house(id: &str, forecast: f64, targets: &[(usize, f64, f64)]) -> OptionDispatch {
        OptionDispatch {
            building_id: id.to_owned(),
            date: "2024-01-15".parse().unwrap(),
            time_zone: "Europe/Stockholm".to_owned(),
            isp_s: 900,
            policy: "rbc".to_owned(),
            guard: Some(GuardPlan {
                settings: GuardSettings::default(),
                targets: targets
                    .iter()
                    .map(|&(index, min_energy_kwh, max_energy_kwh)| CongestedPtu {
                        index,
                        min_energy_kwh,
                        max_energy_kwh,
                    })
                    .collect(),
                available: Vec::new(),
                household_band_c: (20.0, 22.0),
            }),
            congested: Vec::new(),
            forecast_kwh: vec![forecast; 96],
            starts_at: "2024-01-15T15:00:00Z".parse().unwrap(),
            ends_at: "2024-01-15T20:00:00Z".parse().unwrap(),
        }
    }

    fn caps(houses: &[OptionDispatch], index: usize) -> Vec<(f64, f64)> {
        houses
            .iter()
            .map(|d| {
                let t = d
                    .guard
                    .as_ref()
                    .unwrap()
                    .targets
                    .iter()
                    .find(|t| t.index == index)
                    .unwrap();
                (
                    (t.min_energy_kwh * 1e6).round() / 1e6,
                    (t.max_energy_kwh * 1e6).round() / 1e6,
                )
            })
            .collect()
    }

    #[test]
    fn the_houses_that_follow_take_over_what_one_that_does_not_leaves() {
        // Three houses asked to draw at most 0.1, 0.2 and 0.1 kWh of a 0.3 kWh forecast.
        let down = |cap: f64| house("h", 0.3, &[(68, -1.0, cap), (69, -1.0, cap)]);
        let all = vec![down(0.1), down(0.2), down(0.1)];
        let mut houses = all.clone();
        redispatch(&mut houses, &[true, true, true], 0);
        assert_eq!(houses, all, "nobody to make up for");
        // The third runs its forecast: 0.2 kWh over its cap, taken off the others' 0.3 kWh of
        // caps in proportion (a third is left); ISP 68 is past.
        redispatch(&mut houses, &[true, true, false], 69);
        assert_eq!(caps(&houses, 68), caps(&all, 68));
        assert_eq!(
            caps(&houses, 69),
            vec![(-1.0, 0.033333), (-1.0, 0.066667), (-1.0, 0.1)]
        );
        // More than the others can give: their caps go to 0, not below.
        let mut houses = vec![down(0.05), down(0.05), down(0.0)];
        redispatch(&mut houses, &[true, true, false], 0);
        assert_eq!(
            caps(&houses, 69),
            vec![(-1.0, 0.0), (-1.0, 0.0), (-1.0, 0.0)]
        );
        // A request to consume more: floors over a 0.1 kWh forecast, the shortfall shared by how
        // far each floor lies above its forecast.
        let up = |floor: f64| house("h", 0.1, &[(70, floor, 5.0)]);
        let mut houses = vec![up(0.4), up(0.2), up(0.3)];
        redispatch(&mut houses, &[true, true, false], 0);
        assert_eq!(
            caps(&houses, 70),
            vec![(0.55, 5.0), (0.25, 5.0), (0.3, 5.0)]
        );
    }
}
