//! The `Controller` interface (observation in, action out) and the rule-based benchmark.

use crate::action::Action;
use crate::observation::Observation;

/// A controller failed to choose an action (an inference error, for example).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("controller `{controller}`: {reason}")]
pub struct ControllerError {
    pub controller: String,
    pub reason: String,
}

/// Chooses the two actions every control step from the observation.
pub trait Controller: Send {
    /// Name of the controller as the CLI and API show it.
    fn name(&self) -> &str;
    /// The action for the coming control step.
    fn act(&mut self, observation: &Observation) -> Result<Action, ControllerError>;
    /// Whether the action depends on the observation alone (no state kept between steps): a
    /// fresh controller can then take over a run part-way and act as the one before it would.
    fn memoryless(&self) -> bool {
        false
    }
    /// Readies this fresh controller to take a run over part-way, at `observation`: true when it
    /// then acts as the controller that ran so far would (a memoryless one needs nothing; one
    /// whose state shows in the observation reads it from there).
    fn take_over(&mut self, _observation: &Observation) -> bool {
        self.memoryless()
    }
}

/// Chooses the actions of many runs at once, one observation per run in a fixed order: a policy
/// network then makes one call per control step for all of them.
pub trait BatchController: Send {
    fn name(&self) -> &str;
    /// Writes the action of each run for the coming control step into `actions` (cleared
    /// first), in the order of `observations`; the caller keeps the buffer from step to step.
    fn act_batch(
        &mut self,
        observations: &[Observation],
        actions: &mut Vec<Action>,
    ) -> Result<(), ControllerError>;
    /// Whether each run's action depends on its observation alone ([`Controller::memoryless`]).
    fn memoryless(&self) -> bool {
        false
    }
    /// [`Controller::take_over`] for each run, at its observation.
    fn take_over(&mut self, _observations: &[Observation]) -> bool {
        self.memoryless()
    }
}

/// One controller per run, asked one after the other (for controllers with state, such as the
/// RBC).
pub struct EachRun(pub Vec<Box<dyn Controller>>);

impl BatchController for EachRun {
    fn name(&self) -> &str {
        self.0.first().map_or("", |c| c.name())
    }

    fn act_batch(
        &mut self,
        observations: &[Observation],
        actions: &mut Vec<Action>,
    ) -> Result<(), ControllerError> {
        if observations.len() != self.0.len() {
            return Err(ControllerError {
                controller: self.name().to_owned(),
                reason: format!(
                    "{} observations for {} controllers",
                    observations.len(),
                    self.0.len()
                ),
            });
        }
        actions.clear();
        for (c, o) in self.0.iter_mut().zip(observations) {
            actions.push(c.act(o)?);
        }
        Ok(())
    }

    fn memoryless(&self) -> bool {
        self.0.iter().all(|c| c.memoryless())
    }

    fn take_over(&mut self, observations: &[Observation]) -> bool {
        observations.len() == self.0.len()
            && self
                .0
                .iter_mut()
                .zip(observations)
                .fold(true, |all, (c, o)| c.take_over(o) && all)
    }
}

/// The study's rule-based benchmark (SPEC §3): hysteresis on the circulation pump, on (full
/// modulation) when the indoor temperature is at or below 20 °C and off at or above 22 °C, with a
/// fixed heating-curve offset of −1 step. It starts with the pump off.
#[derive(Debug, Clone)]
pub struct Rbc {
    pump_on: bool,
    pub on_at_or_below_c: f64,
    pub off_at_or_above_c: f64,
    pub offset_steps: i32,
}

impl Default for Rbc {
    fn default() -> Self {
        Self::with_band(20.0, 22.0, -1)
    }
}

impl Rbc {
    /// The same rule with other thresholds (°C) and heating-curve offset (steps, −3..=3): for
    /// sensitivity checks against the study's benchmark.
    pub fn with_band(on_at_or_below_c: f64, off_at_or_above_c: f64, offset_steps: i32) -> Self {
        Self {
            pump_on: false,
            on_at_or_below_c,
            off_at_or_above_c,
            offset_steps,
        }
    }

    /// The same rule with the pump as it stands at the run's start: a run started from a
    /// measured state, mid-way through the thermostat's cycle.
    pub fn with_pump_on(mut self, on: bool) -> Self {
        self.pump_on = on;
        self
    }
}

impl Controller for Rbc {
    fn name(&self) -> &str {
        "rbc"
    }

    fn act(&mut self, obs: &Observation) -> Result<Action, ControllerError> {
        if obs.temp_indoor <= self.on_at_or_below_c {
            self.pump_on = true;
        } else if obs.temp_indoor >= self.off_at_or_above_c {
            self.pump_on = false;
        }
        let tenths = if self.pump_on { 10 } else { 0 };
        Action::from_offset_and_tenths(self.offset_steps, tenths).map_err(|e| ControllerError {
            controller: "rbc".into(),
            reason: e.to_string(),
        })
    }

    /// The rule's only state is whether the pump runs, and the observation says what the pump
    /// was last set to (`load_circ`): a run of the rule alone, taken over, goes on as it was.
    fn take_over(&mut self, observation: &Observation) -> bool {
        self.pump_on = observation.load_circ > 0.0;
        true
    }
}

/// The RBC's band as a proportional thermostat: the circulation pump's modulation falls linearly
/// from full at the band's bottom to off at its top (in tenths, as the RBC's actions are), with
/// the RBC's heating-curve offset. It heats as the hysteresis does on average over its cycle,
/// without the switching whose timing moves in jumps with a house's parameters: a calibration
/// fits on it where a cycle's phase would make the fit's cost rough.
#[derive(Debug, Clone)]
pub struct BandProportional {
    pub full_at_or_below_c: f64,
    pub off_at_or_above_c: f64,
    pub offset_steps: i32,
}

impl Default for BandProportional {
    fn default() -> Self {
        let rbc = Rbc::default();
        Self {
            full_at_or_below_c: rbc.on_at_or_below_c,
            off_at_or_above_c: rbc.off_at_or_above_c,
            offset_steps: rbc.offset_steps,
        }
    }
}

impl Controller for BandProportional {
    fn name(&self) -> &str {
        "band_proportional"
    }

    fn act(&mut self, obs: &Observation) -> Result<Action, ControllerError> {
        let share = (self.off_at_or_above_c - obs.temp_indoor)
            / (self.off_at_or_above_c - self.full_at_or_below_c);
        let tenths = (10.0 * share.clamp(0.0, 1.0)).round() as u8;
        Action::from_offset_and_tenths(self.offset_steps, tenths).map_err(|e| ControllerError {
            controller: "band_proportional".into(),
            reason: e.to_string(),
        })
    }

    fn memoryless(&self) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_band_proportional_thermostat_modulates_across_the_rbc_s_band() {
        let mut p = BandProportional::default();
        let mut at = |t: f64| {
            p.act(&Observation {
                temp_indoor: t,
                ..Observation::default()
            })
            .unwrap()
        };
        assert_eq!(at(19.0).pump_modulation(), 1.0);
        assert_eq!(at(20.0).pump_modulation(), 1.0);
        assert!((at(21.0).pump_modulation() - 0.5).abs() < 1e-12);
        assert_eq!(at(22.0).pump_modulation(), 0.0);
        assert_eq!(at(21.0).offset_steps(), Rbc::default().offset_steps);
    }

    #[test]
    fn hysteresis_on_the_pump() {
        let mut rbc = Rbc::default();
        let mut obs = Observation::default();
        let mut act = |t: f64| {
            obs.temp_indoor = t;
            rbc.act(&obs).unwrap()
        };
        assert_eq!(act(21.0).pump_modulation(), 0.0);
        assert_eq!(act(20.0).pump_modulation(), 1.0);
        assert_eq!(act(21.5).pump_modulation(), 1.0, "stays on inside the band");
        assert_eq!(act(22.0).pump_modulation(), 0.0);
        assert_eq!(
            act(20.5).pump_modulation(),
            0.0,
            "stays off inside the band"
        );
        assert_eq!(act(19.0).offset_steps(), -1);
    }

    #[test]
    fn a_rule_started_with_the_pump_on_heats_inside_the_band_until_the_top() {
        let mut rbc = Rbc::default().with_pump_on(true);
        let mut obs = Observation {
            temp_indoor: 21.0,
            ..Observation::default()
        };
        assert_eq!(rbc.act(&obs).unwrap().pump_modulation(), 1.0);
        obs.temp_indoor = 22.0;
        assert_eq!(rbc.act(&obs).unwrap().pump_modulation(), 0.0);
    }

    #[test]
    fn a_fresh_rule_takes_over_with_the_pump_as_it_was_last_set() {
        let mut running = Rbc::default();
        let cold = Observation {
            temp_indoor: 19.5,
            ..Observation::default()
        };
        let inside = Observation {
            temp_indoor: 21.0,
            load_circ: running.act(&cold).unwrap().pump_modulation(),
            ..Observation::default()
        };
        let mut fresh = Rbc::default();
        assert!(fresh.take_over(&inside));
        assert_eq!(fresh.act(&inside), running.act(&inside));
        assert_eq!(fresh.act(&inside).unwrap().pump_modulation(), 1.0);
    }
}
