//! `heatflex_env_core`: the Rust `BuildingEnv` for Python. The Gymnasium class around it is
//! `training/heatflex_gym.py`; observations, actions and rewards are computed here, in the same
//! code the service runs.

use std::sync::Arc;

use chrono::NaiveDate;
use heatflex_env::action::Action;
use heatflex_env::observation::OBSERVATION_NAMES;
use heatflex_env::spec::{PolicySpec, normalise};
use heatflex_env::{
    BuildingEnv, CongestionSchedule, EnvConfig, Forecast, Mode, Period, RewardWeights, ScheduleSpec,
};
use heatflex_fmpy_plant::{FmuOptions, FmuPlant};
use heatflex_house::{Dataset, HouseParams, NativePlant, Plant, PlantError};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

type AnyPlant = Box<dyn Plant + Send>;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn date(field: &str, s: &str) -> PyResult<NaiveDate> {
    s.parse()
        .map_err(|_| PyValueError::new_err(format!("{field}: `{s}` is not a YYYY-MM-DD date")))
}

/// The house environment. Observations come back raw (as the service sees them) or normalised
/// (as the policy network sees them), see `normalise`.
#[pyclass(name = "BuildingEnv", module = "heatflex_env_core", unsendable)]
struct PyBuildingEnv {
    env: BuildingEnv<AnyPlant>,
    normalised: bool,
}

fn observation(obs: &heatflex_env::Observation, normalised: bool) -> Vec<f32> {
    let raw = obs.to_array();
    if normalised {
        normalise(&raw).to_vec()
    } else {
        raw.to_vec()
    }
}

#[pymethods]
impl PyBuildingEnv {
    #[new]
    #[pyo3(signature = (mode = "comfort", flex_rewards = false, start = "2024-09-01", end = "2024-12-31", schedule = "none", forecast = None, plant = "native", normalised = true, weights_json = None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        mode: &str,
        flex_rewards: bool,
        start: &str,
        end: &str,
        schedule: &str,
        forecast: Option<Vec<f64>>,
        plant: &str,
        normalised: bool,
        weights_json: Option<&str>,
    ) -> PyResult<Self> {
        let mode = Mode::parse(mode).ok_or_else(|| {
            PyValueError::new_err(format!(
                "mode: `{mode}` is not comfort, economy or environment"
            ))
        })?;
        let period =
            Period::from_dates(date("start", start)?, date("end", end)?).map_err(value_error)?;
        let schedule = match schedule {
            "none" => ScheduleSpec::None,
            "study" => ScheduleSpec::Study,
            "random" => ScheduleSpec::Random,
            other => match other.strip_prefix("fixed:").map(str::parse::<u64>) {
                Some(Ok(seed)) => ScheduleSpec::Fixed(CongestionSchedule::random(
                    period.start_s,
                    period.end_s,
                    seed,
                )),
                _ => {
                    return Err(PyValueError::new_err(format!(
                        "schedule: `{other}` is not none, study, random or fixed:SEED"
                    )));
                }
            },
        };
        let weights = match weights_json {
            Some(j) => serde_json::from_str::<RewardWeights>(j).map_err(value_error)?,
            None => RewardWeights::default(),
        };
        let forecast = forecast.map(|energy_kwh| Forecast {
            start_s: period.start_s,
            ptu_s: 3600,
            energy_kwh,
        });
        let config = EnvConfig {
            flex_rewards,
            schedule,
            forecast,
            weights,
            ..EnvConfig::new(mode, period)
        };
        let data = Dataset::embedded().map_err(value_error)?;
        let params = HouseParams::default();
        let factory: Box<dyn FnMut(f64) -> Result<AnyPlant, PlantError> + Send + Sync> = match plant
        {
            "native" => {
                let weather = Arc::clone(&data.weather);
                Box::new(move |t| {
                    NativePlant::new(params, Arc::clone(&weather), t)
                        .map(|p| Box::new(p) as AnyPlant)
                        .map_err(|e| PlantError::Failed(e.to_string()))
                })
            }
            other => {
                let Some(path) = other.strip_prefix("fmu:") else {
                    return Err(PyValueError::new_err(format!(
                        "plant: `{other}` is not native or fmu:PATH"
                    )));
                };
                let path = std::path::PathBuf::from(path);
                Box::new(move |t| {
                    FmuPlant::open(&path, &FmuOptions::heatflex(params), t)
                        .map(|p| Box::new(p) as AnyPlant)
                        .map_err(|e| PlantError::Failed(e.to_string()))
                })
            }
        };
        let env =
            BuildingEnv::new(config, Arc::clone(&data.signals), factory).map_err(value_error)?;
        Ok(Self { env, normalised })
    }

    /// Starts an episode; returns the first observation.
    #[pyo3(signature = (seed = None))]
    fn reset(&mut self, seed: Option<u64>) -> PyResult<Vec<f32>> {
        let obs = self
            .env
            .reset(seed)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        Ok(observation(&obs, self.normalised))
    }

    /// One control step: returns (observation, reward, done, info).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        offset_index: i64,
        pump_index: i64,
    ) -> PyResult<(Vec<f32>, f64, bool, Bound<'py, PyDict>)> {
        let action = Action::new(offset_index, pump_index).map_err(value_error)?;
        let step = self
            .env
            .step(action)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let info = PyDict::new(py);
        info.set_item("time_s", step.time_s)?;
        info.set_item("r_comfort", step.reward.comfort)?;
        info.set_item("r_economy", step.reward.economy)?;
        info.set_item("r_environment", step.reward.environment)?;
        info.set_item("r_flexibility", step.reward.flexibility)?;
        Ok((
            observation(&step.observation, self.normalised),
            step.reward.total,
            step.done,
            info,
        ))
    }

    /// The episode's KPIs, flexibility outcomes and hourly energy, as JSON.
    fn summary_json(&mut self) -> PyResult<String> {
        let mut summary = self.env.summary();
        let json = serde_json::json!({
            "kpis": summary.kpis,
            "flex": summary.flex,
            "realised_kwh": std::mem::take(&mut summary.realised.energy_kwh),
            "control_steps": summary.control_steps,
            "reward_sum": summary.reward_sum,
        });
        Ok(json.to_string())
    }

    #[getter]
    fn episode_steps(&self) -> usize {
        self.env.episode_steps()
    }

    #[getter]
    fn start_s(&self) -> i64 {
        self.env.config().period.start_s
    }
}

/// Observation names in policy-input order.
#[pyfunction]
fn observation_names() -> Vec<&'static str> {
    OBSERVATION_NAMES.to_vec()
}

/// The policy spec (observations, units, normalisation, actions) as JSON.
#[pyfunction]
fn spec_json() -> String {
    serde_json::to_string(&PolicySpec::current()).expect("the spec serialises")
}

/// SHA-256 of the policy spec.
#[pyfunction]
fn spec_hash() -> String {
    PolicySpec::current().hash()
}

/// SHA-256 of the policy spec, the default house and the reward weights (what training freezes):
/// the default weights, or those of `weights_json` (a curriculum's `[reward]` table).
#[pyfunction]
#[pyo3(signature = (weights_json = None))]
fn training_hash(weights_json: Option<&str>) -> PyResult<String> {
    Ok(match weights_json {
        Some(j) => heatflex_env::spec::training_hash_with(
            &serde_json::from_str::<RewardWeights>(j).map_err(value_error)?,
        ),
        None => heatflex_env::spec::training_hash(),
    })
}

/// Normalises a raw 28-value observation as the policy network sees it.
#[pyfunction(name = "normalise")]
fn py_normalise(raw: Vec<f32>) -> PyResult<Vec<f32>> {
    let arr: [f32; 28] = raw
        .try_into()
        .map_err(|v: Vec<f32>| PyValueError::new_err(format!("{} values, expected 28", v.len())))?;
    Ok(normalise(&arr).to_vec())
}

#[pymodule]
fn heatflex_env_core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBuildingEnv>()?;
    m.add_function(wrap_pyfunction!(observation_names, m)?)?;
    m.add_function(wrap_pyfunction!(spec_json, m)?)?;
    m.add_function(wrap_pyfunction!(spec_hash, m)?)?;
    m.add_function(wrap_pyfunction!(training_hash, m)?)?;
    m.add_function(wrap_pyfunction!(py_normalise, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
