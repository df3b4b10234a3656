//! A `Plant` that steps any FMI 2.0 co-simulation FMU through FMPy (`FMU2Slave`), with CPython
//! embedded by pyo3. A variable map says which FMU variables play the plant's inputs and
//! measurements. The host decides how Python starts: a binary enables pyo3's `auto-initialize`
//! (or calls `Python::initialize`); inside a Python extension module the interpreter is running.
//!
//! The embedded interpreter does not see a virtual environment by itself (its `sys.executable`
//! is not the venv's). `python_env` finds the project's venv and adds its `site-packages`
//! (running its `.pth` files) before FMPy is imported.

pub mod map;
pub mod python_env;

use std::collections::BTreeMap;
use std::ffi::CString;
use std::path::Path;

use heatflex_house::interface::Output;
use heatflex_house::{HouseParams, Measurements, Plant, PlantError, PlantInput};
use pyo3::buffer::PyBuffer;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyDict, PyList, PyModule};

pub use map::{MappedVariable, VariableMap};

/// Everything that can go wrong opening or running an FMU plant. Every message names the file
/// and, where there is one, the variable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FmuError {
    #[error("FMU {path}: no such file")]
    Missing { path: String },
    #[error("FMU {path}: not a readable FMU ({reason})")]
    Corrupt { path: String, reason: String },
    #[error("FMU {path}: FMI version {version}, heatflex needs FMI 2.0")]
    WrongVersion { path: String, version: String },
    #[error(
        "FMU {path}: no co-simulation interface (model exchange only); heatflex steps co-simulation FMUs"
    )]
    NotCoSimulation { path: String },
    #[error("variable map {map}: {problem}")]
    Map { map: String, problem: String },
    #[error(
        "variable map {map}: `{role}` names variable `{variable}`, which FMU {path} does not have"
    )]
    UnknownVariable {
        map: String,
        path: String,
        role: String,
        variable: String,
    },
    #[error("variable map {map}: `{role}` names `{variable}` in FMU {path}, {problem}")]
    BadVariable {
        map: String,
        path: String,
        role: String,
        variable: String,
        problem: String,
    },
    #[error("{0}")]
    Python(String),
    #[error("FMU {path}: {step} failed: {reason}")]
    Failed {
        path: String,
        step: String,
        reason: String,
    },
}

const GLUE: &str = include_str!("fmpy_glue.py");

/// An output read from the FMU each step.
#[derive(Debug, Clone, Copy)]
struct ReadOutput {
    output: Output,
    conversion: map::Conversion,
}

/// An FMU stepped through FMPy.
pub struct FmuPlant {
    path: String,
    session: Py<PyAny>,
    /// The session's fixed input and output arrays (`Session.bind`), written and read in place.
    input_buffer: PyBuffer<f64>,
    input_conversions: [map::Conversion; 2],
    output_buffer: PyBuffer<f64>,
    /// The output values of the last step, in the order of `outputs`.
    output_values: Vec<f64>,
    outputs: Vec<ReadOutput>,
    time_s: f64,
    last: Measurements,
    closed: bool,
}

/// How the FMU plant is opened.
#[derive(Debug, Clone)]
pub struct FmuOptions {
    pub map: VariableMap,
    /// Where the map came from (for messages).
    pub map_source: String,
    /// House parameters to pass to FMU parameters of the same name (heatflex's own FMU has one
    /// per field); FMU parameters that do not exist are skipped.
    pub house_params: Option<HouseParams>,
}

impl FmuOptions {
    /// Heatflex's own FMU with its own names and these house parameters.
    pub fn heatflex(params: HouseParams) -> Self {
        Self {
            map: VariableMap::heatflex_default(),
            map_source: "(built-in map of the heatflex FMU)".into(),
            house_params: Some(params),
        }
    }
}

fn py_err(py: Python<'_>, e: PyErr) -> String {
    let text = e.to_string();
    let _ = py;
    text.replace('\n', " ")
}

/// The glue module, loaded once per process so that all sessions share its log routing.
fn glue(py: Python<'_>) -> Result<Bound<'_, PyModule>, FmuError> {
    static GLUE_MODULE: PyOnceLock<Py<PyModule>> = PyOnceLock::new();
    python_env::prepare(py)?;
    GLUE_MODULE
        .get_or_try_init(py, || {
            PyModule::from_code(
                py,
                &CString::new(GLUE).expect("no NUL in the glue"),
                c"heatflex_fmpy_glue.py",
                c"heatflex_fmpy_glue",
            )
            .map(Bound::unbind)
        })
        .map(|m| m.bind(py).clone())
        .map_err(|e| {
            FmuError::Python(format!(
                "FMPy could not be loaded in the embedded Python ({}): {}; install it into the project's virtual environment (pip install fmpy)",
                python_env::describe(py),
                py_err(py, e)
            ))
        })
}

impl FmuPlant {
    /// Opens an FMU, checks it and the map against each other, instantiates and initialises it
    /// at simulation time `start_s`.
    pub fn open(path: &Path, options: &FmuOptions, start_s: f64) -> Result<Self, FmuError> {
        let shown = path.display().to_string();
        if !path.is_file() {
            return Err(FmuError::Missing { path: shown });
        }
        Python::attach(|py| Self::open_in(py, path, &shown, options, start_s))
    }

    fn open_in(
        py: Python<'_>,
        path: &Path,
        shown: &str,
        options: &FmuOptions,
        start_s: f64,
    ) -> Result<Self, FmuError> {
        let module = glue(py)?;
        let described = module
            .call_method1("describe", (path.to_string_lossy().as_ref(),))
            .map_err(|e| FmuError::Corrupt {
                path: shown.into(),
                reason: py_err(py, e),
            })?;
        type Variables = BTreeMap<String, (u32, String, String, String)>;
        let (version, identifier, _guid, variables): (String, Option<String>, String, Variables) =
            described.extract().map_err(|e| FmuError::Corrupt {
                path: shown.into(),
                reason: py_err(py, e),
            })?;
        if version != "2.0" {
            return Err(FmuError::WrongVersion {
                path: shown.into(),
                version,
            });
        }
        if identifier.is_none() {
            return Err(FmuError::NotCoSimulation { path: shown.into() });
        }

        let map = &options.map;
        // Outputs convert from the FMU's unit to heatflex's; inputs from heatflex's to the FMU's.
        let lookup =
            |role: &str, var: &MappedVariable, causalities: &[&str], ours: &str, is_input: bool| {
                let (vr, ty, causality, declared) =
                    variables
                        .get(&var.name)
                        .ok_or_else(|| FmuError::UnknownVariable {
                            map: options.map_source.clone(),
                            path: shown.into(),
                            role: role.into(),
                            variable: var.name.clone(),
                        })?;
                let bad = |problem: String| FmuError::BadVariable {
                    map: options.map_source.clone(),
                    path: shown.into(),
                    role: role.into(),
                    variable: var.name.clone(),
                    problem,
                };
                if ty != "Real" {
                    return Err(bad(format!("which is {ty}, not Real")));
                }
                if !causalities.contains(&causality.as_str()) {
                    return Err(bad(format!(
                        "whose causality is {causality}, expected {}",
                        causalities.join(" or ")
                    )));
                }
                if !declared.is_empty() && declared != &var.unit {
                    return Err(bad(format!(
                        "whose declared unit is `{declared}`, the map says `{}`",
                        var.unit
                    )));
                }
                let conversion = if is_input {
                    map::conversion(ours, &var.unit)
                } else {
                    map::conversion(&var.unit, ours)
                }
                .ok_or_else(|| {
                    bad(format!(
                        "unit `{}` is not compatible with `{ours}`",
                        var.unit
                    ))
                })?;
                Ok((*vr, conversion))
            };
        let (hp_vr, hp_conv) = lookup("hp_set", &map.inputs.hp_set, &["input"], "degC", true)?;
        let (pump_vr, pump_conv) = lookup(
            "pump_modulation",
            &map.inputs.pump_modulation,
            &["input"],
            "1",
            true,
        )?;
        let mut output_vrs = Vec::new();
        let mut outputs = Vec::new();
        for (role, var) in &map.outputs {
            let output = Output::from_role(role).ok_or_else(|| FmuError::Map {
                map: options.map_source.clone(),
                problem: format!("unknown output role `{role}`"),
            })?;
            let (vr, conversion) = lookup(role, var, &["output", "local"], output.unit(), false)?;
            output_vrs.push(vr);
            outputs.push(ReadOutput { output, conversion });
        }

        // Start values: house parameters the FMU has, then the map's own.
        let real_starts = PyDict::new(py);
        let integer_starts = PyDict::new(py);
        let set_start = |name: &str, value: f64, origin: &str| -> Result<(), FmuError> {
            match variables.get(name) {
                Some((vr, ty, causality, _)) if causality == "parameter" => {
                    let r = if ty == "Integer" {
                        integer_starts.set_item(*vr, value as i64)
                    } else {
                        real_starts.set_item(*vr, value)
                    };
                    r.map_err(|e| FmuError::Python(py_err(py, e)))
                }
                Some(_) => Err(FmuError::BadVariable {
                    map: options.map_source.clone(),
                    path: shown.into(),
                    role: origin.into(),
                    variable: name.into(),
                    problem: "which is not a parameter".into(),
                }),
                None if origin == "house parameter" => Ok(()),
                None => Err(FmuError::UnknownVariable {
                    map: options.map_source.clone(),
                    path: shown.into(),
                    role: origin.into(),
                    variable: name.into(),
                }),
            }
        };
        if let Some(params) = options.house_params {
            for name in HouseParams::NAMES {
                if variables.contains_key(*name) {
                    set_start(
                        name,
                        params.get(name).unwrap_or_default(),
                        "house parameter",
                    )?;
                }
            }
        }
        for (name, value) in &map.parameters {
            set_start(name, *value, "parameters")?;
        }

        let session = module
            .getattr("Session")
            .and_then(|cls| {
                cls.call1((
                    path.to_string_lossy().as_ref(),
                    start_s,
                    real_starts,
                    integer_starts,
                ))
            })
            .map_err(|e| FmuError::Failed {
                path: shown.into(),
                step: "instantiation and initialisation".into(),
                reason: py_err(py, e),
            })?;
        let failed = |step: &str, e: PyErr| FmuError::Failed {
            path: shown.into(),
            step: step.into(),
            reason: py_err(py, e),
        };
        let input_vrs =
            PyList::new(py, [hp_vr, pump_vr]).map_err(|e| FmuError::Python(py_err(py, e)))?;
        let output_list =
            PyList::new(py, &output_vrs).map_err(|e| FmuError::Python(py_err(py, e)))?;
        let values: Vec<f64> = session
            .call_method1("get", (&output_list,))
            .and_then(|v| v.extract())
            .map_err(|e| failed("reading the initial outputs", e))?;
        let (input_buffer, output_buffer) = session
            .call_method1("bind", (input_vrs, output_list))
            .and_then(|arrays| {
                let (inputs, outputs): (Bound<'_, PyAny>, Bound<'_, PyAny>) = arrays.extract()?;
                Ok((PyBuffer::get(&inputs)?, PyBuffer::get(&outputs)?))
            })
            .map_err(|e| failed("binding the step's arrays", e))?;
        let mut plant = Self {
            path: shown.into(),
            session: session.unbind(),
            input_buffer,
            input_conversions: [hp_conv, pump_conv],
            output_buffer,
            output_values: vec![0.0; output_vrs.len()],
            outputs,
            time_s: start_s,
            last: Measurements::default(),
            closed: false,
        };
        plant.last = plant.measurements_from(&values, start_s, 0.0, &Measurements::default());
        Ok(plant)
    }

    /// Measurements from the FMU's output values; what the map leaves out is derived.
    fn measurements_from(
        &self,
        values: &[f64],
        time_s: f64,
        dt_s: f64,
        previous: &Measurements,
    ) -> Measurements {
        let mut m = Measurements {
            time_s,
            ..Measurements::default()
        };
        let mut has = [false; Output::ALL.len()];
        for (read, v) in self.outputs.iter().zip(values) {
            read.output
                .set(&mut m, v * read.conversion.scale + read.conversion.offset);
            if let Some(i) = Output::ALL.iter().position(|o| *o == read.output) {
                has[i] = true;
            }
        }
        let mapped = |o: Output| has[Output::ALL.iter().position(|x| *x == o).unwrap_or(0)];
        if !mapped(Output::Supply) {
            m.supply_c = m.tank_c;
        }
        if !mapped(Output::Return) {
            m.return_c = m.supply_c;
        }
        if dt_s > 0.0 {
            if !mapped(Output::HpElectricPower) {
                m.hp_electric_w = (m.hp_electric_energy_j - previous.hp_electric_energy_j) / dt_s;
            }
            if !mapped(Output::LoadHeat) && mapped(Output::LoadHeatEnergy) {
                m.load_heat_w = (m.load_heat_energy_j - previous.load_heat_energy_j) / dt_s;
            }
        }
        if !mapped(Output::HpElectricEnergy) {
            m.hp_electric_energy_j = previous.hp_electric_energy_j + m.hp_electric_w * dt_s;
        }
        if !mapped(Output::LoadHeatEnergy) {
            m.load_heat_energy_j = previous.load_heat_energy_j + m.load_heat_w * dt_s;
        }
        if !mapped(Output::Cop) && m.hp_electric_w > 0.0 {
            m.cop = m.hp_heat_w / m.hp_electric_w;
        }
        m
    }

    /// The FMU file this plant runs.
    pub fn path(&self) -> &str {
        &self.path
    }

    fn close(&mut self) {
        if !self.closed {
            self.closed = true;
            Python::attach(|py| {
                let _ = self.session.bind(py).call_method0("close");
            });
        }
    }
}

impl Drop for FmuPlant {
    fn drop(&mut self) {
        self.close();
    }
}

impl Plant for FmuPlant {
    fn time_s(&self) -> f64 {
        self.time_s
    }

    fn measurements(&self) -> Measurements {
        self.last
    }

    fn step(&mut self, input: PlantInput, dt_s: f64) -> Result<Measurements, PlantError> {
        if self.closed {
            return Err(PlantError::Failed(format!(
                "FMU {}: the FMU failed earlier and was closed",
                self.path
            )));
        }
        let [hp, pump] = self.input_conversions;
        let values = [
            input.hp_set_c * hp.scale + hp.offset,
            input.pump_modulation * pump.scale + pump.offset,
        ];
        let t = self.time_s;
        let (session, inputs, outputs) = (&self.session, &self.input_buffer, &self.output_buffer);
        let output_values = &mut self.output_values;
        let result: Result<(), String> = Python::attach(|py| {
            let session = session.bind(py);
            inputs
                .copy_from_slice(py, &values)
                .and_then(|()| session.call_method1("step", (t, dt_s)))
                .and_then(|_| outputs.copy_to_slice(py, output_values))
                .map_err(|e| {
                    let log: String = match session
                        .call_method0("last_messages")
                        .and_then(|m| m.extract())
                    {
                        Ok(l) => l,
                        Err(e2) => format!("<{e2}>"),
                    };
                    let mut reason = py_err(py, e);
                    if !log.is_empty() {
                        reason = format!("{reason}; FMU log: {log}");
                    }
                    reason
                })
        });
        match result {
            Ok(()) => {
                let previous = self.last;
                self.time_s = t + dt_s;
                self.last =
                    self.measurements_from(&self.output_values, self.time_s, dt_s, &previous);
                Ok(self.last)
            }
            Err(reason) => {
                self.close();
                Err(PlantError::Failed(
                    FmuError::Failed {
                        path: self.path.clone(),
                        step: format!("doStep at t = {t} s"),
                        reason,
                    }
                    .to_string(),
                ))
            }
        }
    }
}

/// Where the FMU plant's Python comes from, for messages and checks.
pub fn python_description() -> String {
    Python::attach(|py| {
        let _ = python_env::prepare(py);
        python_env::describe(py)
    })
}
