//! The delivery guard: a shield around a flexibility policy that, during requested PTUs, keeps the
//! heat pump inside what keeps the PTU's electric energy within its bounds, as long as the indoor
//! temperature stays inside the household's comfort band. Outside requested PTUs, and whenever
//! holding the bound would leave the band, the policy acts alone; but an option may pre-heat
//! (`GuardSettings::preheat_s`) before the first requested PTU.
//!
//! The guard overrides the heating-curve offset, the action that switches the compressor: the
//! lowest offset lowers `hpSet` by three curve steps, far enough below the tank for the compressor
//! to stop; the highest raises it as far above, so the compressor runs at full speed. The
//! circulation pump stays the policy's choice — with the compressor held off the house goes on
//! drawing heat from the buffer tank, which is what makes the flexibility — until the tank has
//! cooled to within `tank_reserve_k` of the temperature at which even the lowest setpoint would
//! restart the compressor: then the guard stops the pump, so the house coasts on its own thermal
//! mass (and the band's lower edge ends the hold). Rules and parameters: `docs/api.md`.

use heatflex_house::{HouseParams, full_speed_electric_power_w, heating_curve_c};
use serde::{Deserialize, Serialize};

use crate::action::{Action, OFFSET_CHOICES, PUMP_CHOICES};
use crate::controller::{BatchController, Controller, ControllerError};
use crate::flex::{CongestedPtu, CongestionSchedule};
use crate::observation::Observation;
use crate::period::CONTROL_STEP_S;

/// The guard's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GuardSettings {
    /// Lower edge of the comfort band (°C): at or below it the guard no longer holds the compressor
    /// off.
    pub comfort_min_c: f64,
    /// Upper edge of the comfort band (°C): at or above it the guard no longer forces it on.
    pub comfort_max_c: f64,
    /// Factor on the compressor's full-speed energy of one control step computed at the tank
    /// temperature at the step's start: the tank warms during the step (about 1–2 K at 12 kW in
    /// the reference tank) and the COP falls with it, so the step can draw a few per cent more.
    /// The cap rule multiplies by it, the floor rule divides by it.
    pub step_energy_margin: f64,
    /// While holding the compressor off, the circulation pump is stopped once the tank is within
    /// this of the compressor's restart temperature at the lowest setpoint (K): a few control
    /// steps of the radiators' draw (3–7 kW from the reference tank's 3.1 MJ/K, 0.3–0.7 K per
    /// step).
    pub tank_reserve_k: f64,
    /// Before the first guarded PTU, for this long (s), the guard charges the house and the tank:
    /// compressor at full speed and circulation pump at full flow while the house is cooler than
    /// the band's upper edge, so a hold of the compressor that follows starts from the top of the
    /// band with a hot tank. 0: no pre-heating. Only for requests to consume less (the offer
    /// decides); the energy it takes falls before the requested PTUs and is in the option's
    /// profile and trade-offs.
    #[serde(default)]
    pub preheat_s: f64,
}

impl Default for GuardSettings {
    fn default() -> Self {
        Self {
            comfort_min_c: 20.0,
            comfort_max_c: 22.0,
            step_energy_margin: 1.05,
            tank_reserve_k: 1.0,
            preheat_s: 0.0,
        }
    }
}

/// What the guard did to one control step's action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Override {
    None,
    HoldOff,
    ForceOn,
    /// Compressor and circulation pump at full before the first guarded PTU.
    Preheat,
}

/// The delivery guard's rule and its account of the current PTU: it adjusts the action a
/// controller proposed for each control step. `targets` gives, per guarded PTU, the range of the
/// heat pump's electric energy to keep (kWh, absolute); the run must start at `targets.start_s`
/// and [`GuardRule::adjust`] be called once per control step, as [`DeliveryGuard`] does.
#[derive(Debug, Clone)]
pub struct GuardRule {
    params: HouseParams,
    settings: GuardSettings,
    targets: CongestionSchedule,
    /// PTUs guarded besides the requested ones (a request's available bounds on the PTUs an
    /// option changes around them), each with its energy range (kWh), in order of index.
    available: Vec<CongestedPtu>,
    /// The comfort band the guard keeps in those PTUs (°C): the household's whole band, which
    /// an option using only a share of it for the requested PTUs keeps in reserve for them.
    available_band_c: (f64, f64),
    steps_done: usize,
    ptu: usize,
    ptu_energy_kwh: f64,
    interventions: usize,
    /// The PTUs in which the guard changed an action, in order.
    intervened_ptus: Vec<usize>,
}

impl GuardRule {
    pub fn new(params: HouseParams, settings: GuardSettings, targets: CongestionSchedule) -> Self {
        Self {
            params,
            settings,
            available_band_c: (settings.comfort_min_c, settings.comfort_max_c),
            targets,
            available: Vec::new(),
            steps_done: 0,
            ptu: 0,
            ptu_energy_kwh: 0.0,
            interventions: 0,
            intervened_ptus: Vec::new(),
        }
    }

    /// The same rule keeping `available` PTUs (indices from the run's first, not requested) inside
    /// their energy ranges too, while the house stays inside `band_c`: the cap and floor of the
    /// requested PTUs, but with the household's whole band (a share option keeps the rest of it
    /// for its recovery).
    pub fn keeping_available(
        mut self,
        mut available: Vec<CongestedPtu>,
        band_c: (f64, f64),
    ) -> Self {
        available.sort_by_key(|p| p.index);
        self.available = available;
        self.available_band_c = band_c;
        self
    }

    /// This rule taking over a run forked at the start of control step `step` from a run that
    /// had none of its targets before it: the state the rule over the whole run would be in
    /// there, since it changes nothing before [`GuardRule::first_active_step`]. `step` must start
    /// a PTU: inside one, the rule would count that PTU's energy from the fork only.
    pub fn resumed_at(mut self, step: usize) -> Self {
        if step > 0 {
            self.steps_done = step;
            // The PTU of the step before: the first `account` closes it and starts the new one.
            self.ptu = ((step - 1) as f64 * CONTROL_STEP_S / self.targets.ptu_s as f64) as usize;
        }
        self
    }

    /// Control steps whose action the guard changed.
    pub fn interventions(&self) -> usize {
        self.interventions
    }

    /// The PTUs (numbered from the run's first) in which the guard changed an action, in order.
    pub fn intervened_ptus(&self) -> &[usize] {
        &self.intervened_ptus
    }

    /// The action for the coming control step: `proposed` (by `controller`), or the guard's.
    pub fn adjust(
        &mut self,
        obs: &Observation,
        proposed: Action,
        controller: &str,
    ) -> Result<Action, ControllerError> {
        self.account(obs);
        let (offset_index, pump_index) = match self.rule(obs) {
            Override::None => (proposed.offset_index(), proposed.pump_index()),
            Override::HoldOff => (0, self.pump_while_off(obs, proposed.pump_index())),
            Override::ForceOn => (OFFSET_CHOICES - 1, proposed.pump_index()),
            Override::Preheat => (OFFSET_CHOICES - 1, PUMP_CHOICES - 1),
        };
        self.steps_done += 1;
        if (offset_index, pump_index) == (proposed.offset_index(), proposed.pump_index()) {
            return Ok(proposed);
        }
        self.interventions += 1;
        if self.intervened_ptus.last() != Some(&self.ptu) {
            self.intervened_ptus.push(self.ptu);
        }
        Action::new(offset_index as i64, pump_index as i64).map_err(|e| ControllerError {
            controller: controller.to_owned(),
            reason: e.to_string(),
        })
    }

    /// Follows the energy of the current PTU from the observation of the step that just ended.
    fn account(&mut self, obs: &Observation) {
        let step_h = CONTROL_STEP_S / 3600.0;
        if self.steps_done > 0 {
            self.ptu_energy_kwh += obs.elec_demand * step_h;
        }
        let elapsed_s = self.steps_done as f64 * CONTROL_STEP_S;
        let ptu = (elapsed_s / self.targets.ptu_s as f64) as usize;
        if ptu != self.ptu {
            self.ptu = ptu;
            self.ptu_energy_kwh = 0.0;
        }
    }

    /// What the guard must do in the coming step to keep the current PTU within its target: a
    /// requested PTU's with the settings' band, an available one's with the household's.
    fn rule(&self, obs: &Observation) -> Override {
        let elapsed_s = self.steps_done as f64 * CONTROL_STEP_S;
        let preheat = self.preheat_rule(obs, elapsed_s);
        let requested = self.targets.congested_ptu(self.ptu);
        let (target, (band_min_c, band_max_c)) = match requested {
            Some(t) => (
                t,
                (self.settings.comfort_min_c, self.settings.comfort_max_c),
            ),
            None => match self.available_ptu(self.ptu) {
                Some(t) => (t, self.available_band_c),
                None => return preheat,
            },
        };
        let ptu_end_s = ((self.ptu + 1) as i64 * self.targets.ptu_s) as f64;
        let steps_left = ((ptu_end_s - elapsed_s) / CONTROL_STEP_S).round().max(1.0);
        let full_step_kwh = full_speed_electric_power_w(&self.params, obs.temp_tank) / 1000.0
            * CONTROL_STEP_S
            / 3600.0;
        // Erring on the safe side each way: more for the cap, less for the floor.
        let margin = self.settings.step_energy_margin;
        let used = self.ptu_energy_kwh;
        let tolerance = 1e-9;
        if used + full_step_kwh * margin > target.max_energy_kwh + tolerance
            && obs.temp_indoor > band_min_c
        {
            // Running this step could break the cap.
            Override::HoldOff
        } else if used + full_step_kwh / margin * (steps_left - 1.0)
            < target.min_energy_kwh - tolerance
            && obs.temp_indoor < band_max_c
        {
            // Waiting this step would leave too little time to reach the floor.
            Override::ForceOn
        } else {
            // Inside the bounds either way: a pre-heating goes on (a full step fits the cap).
            preheat
        }
    }

    fn available_ptu(&self, index: usize) -> Option<&CongestedPtu> {
        self.available
            .binary_search_by_key(&index, |p| p.index)
            .ok()
            .map(|i| &self.available[i])
    }

    /// Pre-heat in the window before the first requested PTU, while the house is below the band's
    /// upper edge (inside a guarded PTU only where its cap allows a full step).
    fn preheat_rule(&self, obs: &Observation, elapsed_s: f64) -> Override {
        let Some(first_s) = self.preheat_end_s() else {
            return Override::None;
        };
        let preheating = (first_s - self.settings.preheat_s..first_s).contains(&elapsed_s);
        if self.settings.preheat_s > 0.0
            && preheating
            && obs.temp_indoor < self.settings.comfort_max_c
        {
            Override::Preheat
        } else {
            Override::None
        }
    }

    /// Start of the first requested PTU, from the start of the run (s).
    fn first_guarded_start_s(&self) -> Option<f64> {
        self.targets
            .congested
            .iter()
            .map(|c| c.index)
            .min()
            .map(|i| self.ptu_start_s(i))
    }

    fn ptu_start_s(&self, index: usize) -> f64 {
        (index as i64 * self.targets.ptu_s) as f64
    }

    /// Where pre-heating ends: the start of the first requested PTU.
    fn preheat_end_s(&self) -> Option<f64> {
        self.first_guarded_start_s()
    }

    /// The first control step at which the guard may change an action: its pre-heating's start,
    /// its first requested PTU's or its first available PTU's, whichever is earliest (a fork
    /// before it is exact).
    pub fn first_active_step(&self) -> Option<usize> {
        let preheat_start = self
            .preheat_end_s()
            .map(|end_s| (end_s - self.settings.preheat_s).max(0.0));
        let first_available = self.available.first().map(|p| self.ptu_start_s(p.index));
        preheat_start
            .into_iter()
            .chain(self.first_guarded_start_s())
            .chain(first_available)
            .min_by(f64::total_cmp)
            .map(|start_s| (start_s / CONTROL_STEP_S).floor() as usize)
    }

    /// The pump's index while the compressor is held off: the policy's, or off once the tank is
    /// near the temperature at which the lowest setpoint would restart the compressor.
    fn pump_while_off(&self, obs: &Observation, proposed: u8) -> u8 {
        let lowest_set_c = heating_curve_c(&self.params, obs.temp_outdoor, -3);
        let restart_c = lowest_set_c - self.params.hp_hysteresis_half_width_k;
        if obs.temp_tank <= restart_c + self.settings.tank_reserve_k {
            0
        } else {
            proposed
        }
    }
}

/// A controller wrapped in the delivery guard ([`GuardRule`]).
pub struct DeliveryGuard<'c> {
    inner: &'c mut dyn Controller,
    rule: GuardRule,
}

impl<'c> DeliveryGuard<'c> {
    pub fn new(
        inner: &'c mut dyn Controller,
        params: HouseParams,
        settings: GuardSettings,
        targets: CongestionSchedule,
    ) -> Self {
        Self::with_rule(inner, GuardRule::new(params, settings, targets))
    }

    pub fn with_rule(inner: &'c mut dyn Controller, rule: GuardRule) -> Self {
        Self { inner, rule }
    }

    /// Control steps whose action the guard changed.
    pub fn interventions(&self) -> usize {
        self.rule.interventions()
    }

    /// The rule, with its account of what it did.
    pub fn into_rule(self) -> GuardRule {
        self.rule
    }
}

impl Controller for DeliveryGuard<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn act(&mut self, obs: &Observation) -> Result<Action, ControllerError> {
        // The policy always sees every step, so its own state (if any) follows the run.
        let proposed = self.inner.act(obs)?;
        self.rule.adjust(obs, proposed, self.inner.name())
    }
}

/// A batch controller whose runs each have their own delivery guard (or none): the actions are
/// proposed for all runs in one call, then each run's guard adjusts its own.
pub struct GuardedBatch<'c> {
    pub inner: &'c mut dyn BatchController,
    pub rules: Vec<Option<GuardRule>>,
}

impl BatchController for GuardedBatch<'_> {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn act_batch(
        &mut self,
        observations: &[Observation],
        actions: &mut Vec<Action>,
    ) -> Result<(), ControllerError> {
        self.inner.act_batch(observations, actions)?;
        if actions.len() != self.rules.len() {
            return Err(ControllerError {
                controller: self.inner.name().to_owned(),
                reason: format!("{} actions for {} guards", actions.len(), self.rules.len()),
            });
        }
        let name = self.inner.name();
        for ((rule, obs), action) in self.rules.iter_mut().zip(observations).zip(actions) {
            if let Some(rule) = rule {
                *action = rule.adjust(obs, *action, name)?;
            }
        }
        Ok(())
    }

    fn memoryless(&self) -> bool {
        // Each guard follows its PTU's energy from step to step.
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flex::CongestedPtu;

    /// Always asks for the highest offset, full pump.
    struct Greedy;

    impl Controller for Greedy {
        fn name(&self) -> &str {
            "greedy"
        }
        fn act(&mut self, _: &Observation) -> Result<Action, ControllerError> {
            Ok(Action::new(6, 10).unwrap())
        }
    }

    /// Always asks for the lowest offset and a slow pump.
    struct Idle;

    impl Controller for Idle {
        fn name(&self) -> &str {
            "idle"
        }
        fn act(&mut self, _: &Observation) -> Result<Action, ControllerError> {
            Ok(Action::new(0, 2).unwrap())
        }
    }

    fn targets(min: f64, max: f64) -> CongestionSchedule {
        let mut s = CongestionSchedule::none(0, 7200, 3600);
        s.congested.push(CongestedPtu {
            index: 1,
            min_energy_kwh: min,
            max_energy_kwh: max,
        });
        s
    }

    fn observation(indoor_c: f64, elec_kw: f64) -> Observation {
        Observation {
            temp_indoor: indoor_c,
            temp_tank: 40.0,
            elec_demand: elec_kw,
            ..Observation::default()
        }
    }

    #[test]
    fn holds_the_compressor_off_once_the_cap_is_near_and_not_outside_requested_ptus() {
        let mut greedy = Greedy;
        let params = HouseParams::default();
        let mut guard = DeliveryGuard::new(
            &mut greedy,
            params,
            GuardSettings::default(),
            targets(0.0, 0.5),
        );
        // First hour: not requested, the policy acts alone.
        for _ in 0..12 {
            assert_eq!(
                guard.act(&observation(21.0, 3.0)).unwrap().offset_steps(),
                3
            );
        }
        // Requested hour with a 0.5 kWh cap: the policy runs while a full step still fits.
        let full_kw = full_speed_electric_power_w(&params, 40.0) / 1000.0;
        let step_kwh = full_kw * CONTROL_STEP_S / 3600.0 * 1.05;
        let allowed_steps = (0.5 / step_kwh).floor() as usize;
        let mut offsets = Vec::new();
        for i in 0..12 {
            let previous_kw = if i == 0 {
                3.0
            } else if offsets.last() == Some(&3) {
                full_kw
            } else {
                0.0
            };
            offsets.push(
                guard
                    .act(&observation(21.0, previous_kw))
                    .unwrap()
                    .offset_steps(),
            );
        }
        let running = offsets.iter().filter(|o| **o == 3).count();
        assert!(
            running <= allowed_steps,
            "{offsets:?} with {allowed_steps} allowed"
        );
        assert!(offsets.contains(&-3), "{offsets:?}");
        assert_eq!(guard.interventions(), 12 - running);
        assert_eq!(
            guard
                .act(&observation(21.0, 0.0))
                .unwrap()
                .pump_modulation(),
            1.0
        );
    }

    #[test]
    fn stops_the_pump_before_the_cooling_tank_would_restart_the_compressor() {
        let mut greedy = Greedy;
        let params = HouseParams::default();
        let mut guard = DeliveryGuard::new(
            &mut greedy,
            params,
            GuardSettings::default(),
            targets(0.0, 0.0),
        );
        for _ in 0..12 {
            guard.act(&observation(21.0, 0.0)).unwrap();
        }
        // At 0 °C outdoors the lowest setpoint restarts the compressor below 40 − 9 − 0.5 °C.
        let restart_c = heating_curve_c(&params, 0.0, -3) - params.hp_hysteresis_half_width_k;
        let at = |tank_c: f64| Observation {
            temp_tank: tank_c,
            ..observation(21.0, 0.0)
        };
        let warm = guard.act(&at(restart_c + 3.0)).unwrap();
        assert_eq!((warm.offset_steps(), warm.pump_modulation()), (-3, 1.0));
        let cool = guard.act(&at(restart_c + 0.5)).unwrap();
        assert_eq!((cool.offset_steps(), cool.pump_modulation()), (-3, 0.0));
    }

    #[test]
    fn yields_to_comfort_at_the_band_edge_and_forces_on_for_a_floor() {
        let mut greedy = Greedy;
        let mut guard = DeliveryGuard::new(
            &mut greedy,
            HouseParams::default(),
            GuardSettings::default(),
            targets(0.0, 0.0),
        );
        for _ in 0..12 {
            guard.act(&observation(21.0, 0.0)).unwrap();
        }
        // Cap 0 kWh but the house is at the band's lower edge: the policy keeps its action.
        assert_eq!(
            guard.act(&observation(20.0, 0.0)).unwrap().offset_steps(),
            3
        );
        assert_eq!(
            guard.act(&observation(20.5, 0.0)).unwrap().offset_steps(),
            -3
        );

        let mut idle = Idle;
        // A floor of 2.5 kWh in the hour: the guard starts the compressor in time.
        let mut guard = DeliveryGuard::new(
            &mut idle,
            HouseParams::default(),
            GuardSettings::default(),
            targets(2.5, 10.0),
        );
        for _ in 0..12 {
            guard.act(&observation(21.0, 0.0)).unwrap();
        }
        let first = guard.act(&observation(21.0, 0.0)).unwrap();
        assert_eq!(first.offset_steps(), -3, "a full hour is left: no need yet");
        // The compressor draws full power in the steps the guard forces on, nothing otherwise.
        let full_kw = full_speed_electric_power_w(&HouseParams::default(), 40.0) / 1000.0;
        let (mut forced, mut previous) = (0, first);
        for _ in 0..11 {
            let kw = if previous.offset_steps() == 3 {
                full_kw
            } else {
                0.0
            };
            previous = guard.act(&observation(21.0, kw)).unwrap();
            if previous.offset_steps() == 3 {
                forced += 1;
            }
        }
        let reached = forced as f64 * full_kw * CONTROL_STEP_S / 3600.0;
        assert!(
            reached >= 2.5 - 1e-9,
            "{forced} steps forced on: {reached} kWh"
        );
    }

    #[test]
    fn pre_heats_before_the_first_guarded_ptu_up_to_the_bands_upper_edge() {
        let mut idle = Idle;
        let settings = GuardSettings {
            preheat_s: 1800.0,
            ..GuardSettings::default()
        };
        // The guarded PTU is the second hour; pre-heating the half hour before it.
        let mut guard = DeliveryGuard::new(
            &mut idle,
            HouseParams::default(),
            settings,
            targets(0.0, 0.0),
        );
        let actions: Vec<Action> = (0..12)
            .map(|_| guard.act(&observation(21.0, 0.0)).unwrap())
            .collect();
        let full = |a: &Action| a.offset_steps() == 3 && a.pump_modulation() == 1.0;
        assert!(
            actions[..6].iter().all(|a| a.offset_steps() == -3),
            "{actions:?}"
        );
        assert!(actions[6..].iter().all(full), "{actions:?}");
        assert_eq!(guard.rule.first_active_step(), Some(6));
        // At the band's upper edge the policy acts again; in the guarded PTU the cap holds off.
        let mut guard = DeliveryGuard::new(
            &mut idle,
            HouseParams::default(),
            settings,
            targets(0.0, 0.0),
        );
        for _ in 0..6 {
            guard.act(&observation(21.0, 0.0)).unwrap();
        }
        assert_eq!(
            guard
                .act(&observation(22.0, 0.0))
                .unwrap()
                .pump_modulation(),
            0.2
        );
        assert!(full(&guard.act(&observation(21.9, 0.0)).unwrap()));
        // Without pre-heating the guard acts from the guarded PTU only.
        let plain = GuardRule::new(
            HouseParams::default(),
            GuardSettings::default(),
            targets(0.0, 0.0),
        );
        assert_eq!(plain.first_active_step(), Some(12));
    }

    /// Pre-heating in an hour the request caps (an Available PTU before the requested one): full
    /// steps while one still fits the cap, then held off; the rule records the hours it acted in.
    #[test]
    fn pre_heats_inside_an_available_cap_and_records_where_it_acted() {
        let params = HouseParams::default();
        let settings = GuardSettings {
            preheat_s: 3600.0,
            ..GuardSettings::default()
        };
        let mut schedule = CongestionSchedule::none(0, 3 * 3600, 3600);
        schedule.congested = vec![CongestedPtu {
            index: 2,
            min_energy_kwh: 0.0,
            max_energy_kwh: 10.0,
        }];
        let cap = CongestedPtu {
            index: 1,
            min_energy_kwh: 0.0,
            max_energy_kwh: 0.5,
        };
        let rule =
            GuardRule::new(params, settings, schedule).keeping_available(vec![cap], (20.0, 22.0));
        assert_eq!(rule.first_active_step(), Some(12), "the pre-heating's hour");
        let mut idle = Idle;
        let mut guard = DeliveryGuard::with_rule(&mut idle, rule);
        let full_kw = full_speed_electric_power_w(&params, 40.0) / 1000.0;
        let mut previous_full = false;
        let mut full_steps = [0; 3];
        for step in 0..36 {
            let kw = if previous_full { full_kw } else { 0.0 };
            let action = guard.act(&observation(21.0, kw)).unwrap();
            previous_full = action.offset_steps() == 3;
            full_steps[step / 12] += previous_full as usize;
        }
        let step_kwh = full_kw * CONTROL_STEP_S / 3600.0 * 1.05;
        assert_eq!(full_steps[0], 0, "before the pre-heating: the policy's own");
        assert!(
            full_steps[1] >= 1 && full_steps[1] as f64 <= (0.5 / step_kwh).floor(),
            "{full_steps:?}"
        );
        assert_eq!(full_steps[2], 0, "no pre-heating in the requested hour");
        assert_eq!(guard.into_rule().intervened_ptus(), [1]);
    }

    /// An option using half the band holds the requested hour only down to the band's middle,
    /// but keeps an available hour's cap with the household's whole band: the rest of the band is
    /// its reserve for the recovery.
    #[test]
    fn an_available_cap_is_kept_with_the_households_whole_band() {
        let settings = GuardSettings {
            comfort_min_c: 21.0,
            comfort_max_c: 21.0,
            ..GuardSettings::default()
        };
        let mut schedule = CongestionSchedule::none(0, 3 * 3600, 3600);
        schedule.congested = vec![CongestedPtu {
            index: 1,
            min_energy_kwh: 0.0,
            max_energy_kwh: 0.0,
        }];
        let cap = CongestedPtu {
            index: 2,
            min_energy_kwh: 0.0,
            max_energy_kwh: 0.0,
        };
        let rule = GuardRule::new(HouseParams::default(), settings, schedule)
            .keeping_available(vec![cap], (20.0, 22.0));
        assert_eq!(rule.first_active_step(), Some(12));
        let mut greedy = Greedy;
        let mut guard = DeliveryGuard::with_rule(&mut greedy, rule);
        for _ in 0..12 {
            assert_eq!(
                guard.act(&observation(20.6, 0.0)).unwrap().offset_steps(),
                3
            );
        }
        // The requested hour at 20.6 °C: below the half band's edge, the policy heats.
        assert_eq!(
            guard.act(&observation(20.6, 0.0)).unwrap().offset_steps(),
            3
        );
        for _ in 0..11 {
            guard.act(&observation(20.6, 0.0)).unwrap();
        }
        // The available hour at 20.6 °C: inside the household's band, the cap holds.
        assert_eq!(
            guard.act(&observation(20.6, 0.0)).unwrap().offset_steps(),
            -3
        );
        assert_eq!(
            guard.act(&observation(19.9, 0.0)).unwrap().offset_steps(),
            3
        );
    }
}
