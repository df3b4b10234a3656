//! The FMI 2.0 co-simulation C API around the native house model. All 34 `fmi2*` functions are
//! exported; the ones this FMU does not support (FMU state, derivatives, asynchronous steps) log
//! an error and answer `fmi2Error` (status inquiries answer `fmi2Discard`).

#![allow(non_snake_case, non_camel_case_types, clippy::missing_safety_doc)]

use std::ffi::{CStr, CString, c_char, c_int, c_uint, c_void};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::PathBuf;
use std::sync::Arc;

use heatflex_house::weather::GROUND_ALBEDO;
use heatflex_house::{
    HouseParams, Measurements, NativePlant, Plant, PlantInput, WeatherSeries, calendar, data,
};

use crate::description::{self, Var};

pub type fmi2Component = *mut c_void;
pub type fmi2ComponentEnvironment = *mut c_void;
pub type fmi2FMUstate = *mut c_void;
pub type fmi2ValueReference = c_uint;
pub type fmi2Real = f64;
pub type fmi2Integer = c_int;
pub type fmi2Boolean = c_int;
pub type fmi2String = *const c_char;
pub type fmi2Byte = c_char;
pub type fmi2Status = c_int;
pub type fmi2StatusKind = c_int;
pub type fmi2Type = c_int;

pub const FMI2_OK: fmi2Status = 0;
pub const FMI2_WARNING: fmi2Status = 1;
pub const FMI2_DISCARD: fmi2Status = 2;
pub const FMI2_ERROR: fmi2Status = 3;
pub const FMI2_FATAL: fmi2Status = 4;
const FMI2_COSIMULATION: fmi2Type = 1;

pub type fmi2CallbackLogger = unsafe extern "C" fn(
    fmi2ComponentEnvironment,
    fmi2String,
    fmi2Status,
    fmi2String,
    fmi2String,
    ...
);

#[repr(C)]
pub struct fmi2CallbackFunctions {
    pub logger: Option<fmi2CallbackLogger>,
    pub allocateMemory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub freeMemory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub stepFinished: Option<unsafe extern "C" fn(fmi2ComponentEnvironment, fmi2Status)>,
    pub componentEnvironment: fmi2ComponentEnvironment,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Instantiated,
    Initialization,
    StepMode,
    Terminated,
    Failed,
}

struct Instance {
    name: CString,
    logger: Option<fmi2CallbackLogger>,
    environment: fmi2ComponentEnvironment,
    logging_on: bool,
    weather: Arc<WeatherSeries>,
    params: HouseParams,
    input: PlantInput,
    start_time_s: f64,
    plant: Option<NativePlant>,
    phase: Phase,
}

impl Instance {
    fn log(&self, status: fmi2Status, category: &str, message: &str) {
        if status == FMI2_OK && !self.logging_on {
            return;
        }
        if let Some(logger) = self.logger {
            // The message is a printf format string for the logger: escape `%`.
            let msg =
                CString::new(message.replace('%', "%%").replace('\0', " ")).unwrap_or_default();
            let cat = CString::new(category).unwrap_or_default();
            unsafe {
                logger(
                    self.environment,
                    self.name.as_ptr(),
                    status,
                    cat.as_ptr(),
                    msg.as_ptr(),
                )
            };
        }
    }

    fn error(&mut self, function: &str, message: &str) -> fmi2Status {
        self.log(
            FMI2_ERROR,
            "logStatusError",
            &format!("{function}: {message}"),
        );
        FMI2_ERROR
    }

    /// The measurements to report: the plant's once initialised, else the initial state.
    fn measurements(&self) -> Measurements {
        match &self.plant {
            Some(p) => p.measurements(),
            None => NativePlant::new(self.params, Arc::clone(&self.weather), self.start_time_s)
                .map(|p| p.measurements())
                .unwrap_or_default(),
        }
    }

    fn parameters_settable(&self) -> bool {
        matches!(self.phase, Phase::Instantiated | Phase::Initialization)
    }
}

/// Runs an exported function's body; a panic becomes `fmi2Fatal` instead of unwinding into C.
fn guarded(f: impl FnOnce() -> fmi2Status) -> fmi2Status {
    catch_unwind(AssertUnwindSafe(f)).unwrap_or(FMI2_FATAL)
}

unsafe fn instance<'a>(c: fmi2Component) -> Option<&'a mut Instance> {
    unsafe { (c as *mut Instance).as_mut() }
}

unsafe fn text(s: fmi2String) -> Option<String> {
    if s.is_null() {
        None
    } else {
        Some(unsafe { CStr::from_ptr(s) }.to_string_lossy().into_owned())
    }
}

/// A `file:` URI as a path (`file:///a/b`, `file:/a/b`, with %-escapes).
fn path_from_uri(uri: &str) -> Option<PathBuf> {
    let rest = uri
        .strip_prefix("file://localhost")
        .or_else(|| uri.strip_prefix("file://"))
        .or_else(|| uri.strip_prefix("file:"))?;
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' && i + 2 < bytes.len() {
            let hex = std::str::from_utf8(&bytes[i + 1..i + 3]).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    Some(PathBuf::from(String::from_utf8(out).ok()?))
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetTypesPlatform() -> fmi2String {
    c"default".as_ptr()
}

#[unsafe(no_mangle)]
pub extern "C" fn fmi2GetVersion() -> fmi2String {
    c"2.0".as_ptr()
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetDebugLogging(
    c: fmi2Component,
    logging_on: fmi2Boolean,
    _n_categories: usize,
    _categories: *const fmi2String,
) -> fmi2Status {
    guarded(|| match unsafe { instance(c) } {
        Some(inst) => {
            inst.logging_on = logging_on != 0;
            FMI2_OK
        }
        None => FMI2_ERROR,
    })
}

/// Logs through the caller's logger before an instance exists.
unsafe fn log_without_instance(
    functions: *const fmi2CallbackFunctions,
    name: fmi2String,
    message: &str,
) {
    let Some(f) = (unsafe { functions.as_ref() }) else {
        return;
    };
    if let Some(logger) = f.logger {
        let msg = CString::new(message.replace('%', "%%")).unwrap_or_default();
        let fallback = c"heatflex_house";
        let name = if name.is_null() {
            fallback.as_ptr()
        } else {
            name
        };
        unsafe {
            logger(
                f.componentEnvironment,
                name,
                FMI2_ERROR,
                c"logStatusError".as_ptr(),
                msg.as_ptr(),
            )
        };
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Instantiate(
    instance_name: fmi2String,
    fmu_type: fmi2Type,
    fmu_guid: fmi2String,
    fmu_resource_location: fmi2String,
    functions: *const fmi2CallbackFunctions,
    _visible: fmi2Boolean,
    logging_on: fmi2Boolean,
) -> fmi2Component {
    let result = catch_unwind(AssertUnwindSafe(|| -> Result<Box<Instance>, String> {
        if fmu_type != FMI2_COSIMULATION {
            return Err("fmi2Instantiate: this FMU supports co-simulation only".into());
        }
        let guid = unsafe { text(fmu_guid) }.unwrap_or_default();
        if guid != description::guid() {
            return Err(format!(
                "fmi2Instantiate: GUID {guid} does not match this binary's {}",
                description::guid()
            ));
        }
        let location = unsafe { text(fmu_resource_location) }
            .ok_or("fmi2Instantiate: no resource location given")?;
        let dir = path_from_uri(&location).ok_or_else(|| {
            format!("fmi2Instantiate: resource location `{location}` is not a file URI")
        })?;
        let weather_path = dir.join(description::WEATHER_RESOURCE);
        let epw = data::load_epw(&weather_path).map_err(|e| format!("fmi2Instantiate: {e}"))?;
        let name = unsafe { text(instance_name) }.unwrap_or_else(|| "heatflex_house".into());
        let (logger, environment) = match unsafe { functions.as_ref() } {
            Some(f) => (f.logger, f.componentEnvironment),
            None => (None, std::ptr::null_mut()),
        };
        Ok(Box::new(Instance {
            name: CString::new(name).unwrap_or_default(),
            logger,
            environment,
            logging_on: logging_on != 0,
            weather: Arc::new(WeatherSeries::from_epw(&epw, GROUND_ALBEDO)),
            params: HouseParams::default(),
            input: PlantInput {
                hp_set_c: 40.0,
                pump_modulation: 0.0,
            },
            start_time_s: 0.0,
            plant: None,
            phase: Phase::Instantiated,
        }))
    }));
    match result {
        Ok(Ok(inst)) => Box::into_raw(inst) as fmi2Component,
        Ok(Err(message)) => {
            unsafe { log_without_instance(functions, instance_name, &message) };
            std::ptr::null_mut()
        }
        Err(_) => std::ptr::null_mut(),
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeInstance(c: fmi2Component) {
    if !c.is_null() {
        drop(unsafe { Box::from_raw(c as *mut Instance) });
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetupExperiment(
    c: fmi2Component,
    _tolerance_defined: fmi2Boolean,
    _tolerance: fmi2Real,
    start_time: fmi2Real,
    _stop_time_defined: fmi2Boolean,
    _stop_time: fmi2Real,
) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        if inst.phase != Phase::Instantiated {
            return inst.error(
                "fmi2SetupExperiment",
                "only allowed right after instantiation",
            );
        }
        if !(0.0..calendar::SECONDS as f64).contains(&start_time) {
            return inst.error(
                "fmi2SetupExperiment",
                &format!(
                    "start time {start_time} s lies outside the weather calendar 0..{} s",
                    calendar::SECONDS
                ),
            );
        }
        inst.start_time_s = start_time;
        FMI2_OK
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2EnterInitializationMode(c: fmi2Component) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        if inst.phase != Phase::Instantiated {
            return inst.error("fmi2EnterInitializationMode", "not after instantiation");
        }
        inst.phase = Phase::Initialization;
        FMI2_OK
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2ExitInitializationMode(c: fmi2Component) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        if inst.phase != Phase::Initialization {
            return inst.error("fmi2ExitInitializationMode", "not in initialization mode");
        }
        match NativePlant::new(inst.params, Arc::clone(&inst.weather), inst.start_time_s) {
            Ok(plant) => {
                inst.plant = Some(plant);
                inst.phase = Phase::StepMode;
                FMI2_OK
            }
            Err(e) => {
                inst.phase = Phase::Failed;
                inst.error("fmi2ExitInitializationMode", &e.to_string())
            }
        }
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Terminate(c: fmi2Component) -> fmi2Status {
    guarded(|| match unsafe { instance(c) } {
        Some(inst) => {
            inst.phase = Phase::Terminated;
            FMI2_OK
        }
        None => FMI2_ERROR,
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2Reset(c: fmi2Component) -> fmi2Status {
    guarded(|| match unsafe { instance(c) } {
        Some(inst) => {
            inst.params = HouseParams::default();
            inst.plant = None;
            inst.start_time_s = 0.0;
            inst.phase = Phase::Instantiated;
            FMI2_OK
        }
        None => FMI2_ERROR,
    })
}

/// Reads `n` elements of a C array (an empty slice for a null pointer with n = 0).
unsafe fn slice<'a, T>(p: *const T, n: usize) -> &'a [T] {
    if n == 0 || p.is_null() {
        &[]
    } else {
        unsafe { std::slice::from_raw_parts(p, n) }
    }
}

unsafe fn slice_mut<'a, T>(p: *mut T, n: usize) -> &'a mut [T] {
    if n == 0 || p.is_null() {
        &mut []
    } else {
        unsafe { std::slice::from_raw_parts_mut(p, n) }
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Real,
) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        let (vrs, out) = unsafe { (slice(vr, nvr), slice_mut(value, nvr)) };
        let m = inst.measurements();
        for (r, v) in vrs.iter().zip(out.iter_mut()) {
            *v = match description::variable(*r) {
                Some(Var::HpSet) => inst.input.hp_set_c,
                Some(Var::Pump) => inst.input.pump_modulation,
                Some(Var::Output(o)) => o.get(&m),
                Some(Var::Param(i)) if !description::is_integer_param(HouseParams::NAMES[i]) => {
                    inst.params.get(HouseParams::NAMES[i]).unwrap_or(f64::NAN)
                }
                _ => return inst.error("fmi2GetReal", &format!("no Real variable with vr {r}")),
            };
        }
        FMI2_OK
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *mut fmi2Integer,
) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        let (vrs, out) = unsafe { (slice(vr, nvr), slice_mut(value, nvr)) };
        for (r, v) in vrs.iter().zip(out.iter_mut()) {
            *v = match description::variable(*r) {
                Some(Var::Param(i)) if description::is_integer_param(HouseParams::NAMES[i]) => {
                    inst.params.get(HouseParams::NAMES[i]).unwrap_or(0.0) as fmi2Integer
                }
                _ => {
                    return inst.error(
                        "fmi2GetInteger",
                        &format!("no Integer variable with vr {r}"),
                    );
                }
            };
        }
        FMI2_OK
    })
}

fn set_param(inst: &mut Instance, function: &str, index: usize, value: f64) -> fmi2Status {
    let name = HouseParams::NAMES[index];
    if !inst.parameters_settable() {
        return inst.error(
            function,
            &format!("parameter {name} is fixed and cannot be set after initialization"),
        );
    }
    match inst.params.set(name, value) {
        Ok(()) => FMI2_OK,
        Err(e) => inst.error(function, &e.to_string()),
    }
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetReal(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Real,
) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        let (vrs, vals) = unsafe { (slice(vr, nvr), slice(value, nvr)) };
        for (r, v) in vrs.iter().zip(vals) {
            let status = match description::variable(*r) {
                Some(Var::HpSet) => {
                    inst.input.hp_set_c = *v;
                    FMI2_OK
                }
                Some(Var::Pump) => {
                    inst.input.pump_modulation = *v;
                    FMI2_OK
                }
                Some(Var::Param(i)) if !description::is_integer_param(HouseParams::NAMES[i]) => {
                    set_param(inst, "fmi2SetReal", i, *v)
                }
                Some(Var::Output(o)) => inst.error(
                    "fmi2SetReal",
                    &format!("vr {r} ({}) is an output and not settable", o.fmu_name()),
                ),
                _ => inst.error(
                    "fmi2SetReal",
                    &format!("no settable Real variable with vr {r}"),
                ),
            };
            if status != FMI2_OK {
                return status;
            }
        }
        FMI2_OK
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetInteger(
    c: fmi2Component,
    vr: *const fmi2ValueReference,
    nvr: usize,
    value: *const fmi2Integer,
) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        let (vrs, vals) = unsafe { (slice(vr, nvr), slice(value, nvr)) };
        for (r, v) in vrs.iter().zip(vals) {
            let status = match description::variable(*r) {
                Some(Var::Param(i)) if description::is_integer_param(HouseParams::NAMES[i]) => {
                    set_param(inst, "fmi2SetInteger", i, *v as f64)
                }
                _ => inst.error(
                    "fmi2SetInteger",
                    &format!("no Integer variable with vr {r}"),
                ),
            };
            if status != FMI2_OK {
                return status;
            }
        }
        FMI2_OK
    })
}

/// This FMU has no Boolean or String variables: an empty request succeeds, anything else fails.
fn no_variables(c: fmi2Component, function: &str, nvr: usize) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        if nvr == 0 {
            FMI2_OK
        } else {
            inst.error(function, "this FMU has no variables of this type")
        }
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetBoolean(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    nvr: usize,
    _value: *mut fmi2Boolean,
) -> fmi2Status {
    no_variables(c, "fmi2GetBoolean", nvr)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetString(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    nvr: usize,
    _value: *mut fmi2String,
) -> fmi2Status {
    no_variables(c, "fmi2GetString", nvr)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetBoolean(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    nvr: usize,
    _value: *const fmi2Boolean,
) -> fmi2Status {
    no_variables(c, "fmi2SetBoolean", nvr)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetString(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    nvr: usize,
    _value: *const fmi2String,
) -> fmi2Status {
    no_variables(c, "fmi2SetString", nvr)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2DoStep(
    c: fmi2Component,
    current_communication_point: fmi2Real,
    communication_step_size: fmi2Real,
    _no_set_fmu_state_prior: fmi2Boolean,
) -> fmi2Status {
    guarded(|| {
        let Some(inst) = (unsafe { instance(c) }) else {
            return FMI2_ERROR;
        };
        if inst.phase != Phase::StepMode {
            return inst.error("fmi2DoStep", "not initialised (or failed/terminated)");
        }
        let Some(plant) = inst.plant.as_mut() else {
            return FMI2_ERROR;
        };
        let now = plant.time_s();
        if (current_communication_point - now).abs() > 1e-6 * now.abs().max(1.0) {
            return inst.error(
                "fmi2DoStep",
                &format!(
                    "communication point {current_communication_point} s differs from the FMU's time {now} s"
                ),
            );
        }
        let end = now + communication_step_size;
        if end > calendar::SECONDS as f64 + 1e-6 {
            inst.phase = Phase::Failed;
            return inst.error(
                "fmi2DoStep",
                &format!(
                    "step to {end} s goes beyond the weather calendar (0..{} s)",
                    calendar::SECONDS
                ),
            );
        }
        let input = inst.input;
        match plant.step(input, communication_step_size) {
            Ok(_) => FMI2_OK,
            Err(e) => {
                inst.phase = Phase::Failed;
                inst.error("fmi2DoStep", &e.to_string())
            }
        }
    })
}

fn unsupported(c: fmi2Component, function: &str) -> fmi2Status {
    guarded(|| match unsafe { instance(c) } {
        Some(inst) => inst.error(function, "not supported by this FMU"),
        None => FMI2_ERROR,
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2CancelStep(c: fmi2Component) -> fmi2Status {
    unsupported(c, "fmi2CancelStep")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetFMUstate(c: fmi2Component, _s: *mut fmi2FMUstate) -> fmi2Status {
    unsupported(c, "fmi2GetFMUstate")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetFMUstate(c: fmi2Component, _s: fmi2FMUstate) -> fmi2Status {
    unsupported(c, "fmi2SetFMUstate")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2FreeFMUstate(c: fmi2Component, _s: *mut fmi2FMUstate) -> fmi2Status {
    unsupported(c, "fmi2FreeFMUstate")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
    c: fmi2Component,
    _s: fmi2FMUstate,
    _size: *mut usize,
) -> fmi2Status {
    unsupported(c, "fmi2SerializedFMUstateSize")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SerializeFMUstate(
    c: fmi2Component,
    _s: fmi2FMUstate,
    _bytes: *mut fmi2Byte,
    _size: usize,
) -> fmi2Status {
    unsupported(c, "fmi2SerializeFMUstate")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
    c: fmi2Component,
    _bytes: *const fmi2Byte,
    _size: usize,
    _s: *mut fmi2FMUstate,
) -> fmi2Status {
    unsupported(c, "fmi2DeSerializeFMUstate")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
    c: fmi2Component,
    _unknown: *const fmi2ValueReference,
    _n_unknown: usize,
    _known: *const fmi2ValueReference,
    _n_known: usize,
    _dv_known: *const fmi2Real,
    _dv_unknown: *mut fmi2Real,
) -> fmi2Status {
    unsupported(c, "fmi2GetDirectionalDerivative")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *const fmi2Real,
) -> fmi2Status {
    unsupported(c, "fmi2SetRealInputDerivatives")
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
    c: fmi2Component,
    _vr: *const fmi2ValueReference,
    _nvr: usize,
    _order: *const fmi2Integer,
    _value: *mut fmi2Real,
) -> fmi2Status {
    unsupported(c, "fmi2GetRealOutputDerivatives")
}

/// This FMU never runs steps asynchronously, so there is no status to report.
fn no_status(c: fmi2Component) -> fmi2Status {
    guarded(|| match unsafe { instance(c) } {
        Some(inst) => {
            inst.log(
                FMI2_WARNING,
                "logStatusDiscard",
                "status inquiries are not supported (steps are synchronous)",
            );
            FMI2_DISCARD
        }
        None => FMI2_ERROR,
    })
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetStatus(
    c: fmi2Component,
    _kind: fmi2StatusKind,
    _value: *mut fmi2Status,
) -> fmi2Status {
    no_status(c)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetRealStatus(
    c: fmi2Component,
    _kind: fmi2StatusKind,
    _value: *mut fmi2Real,
) -> fmi2Status {
    no_status(c)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetIntegerStatus(
    c: fmi2Component,
    _kind: fmi2StatusKind,
    _value: *mut fmi2Integer,
) -> fmi2Status {
    no_status(c)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetBooleanStatus(
    c: fmi2Component,
    _kind: fmi2StatusKind,
    _value: *mut fmi2Boolean,
) -> fmi2Status {
    no_status(c)
}

#[unsafe(no_mangle)]
pub unsafe extern "C" fn fmi2GetStringStatus(
    c: fmi2Component,
    _kind: fmi2StatusKind,
    _value: *mut fmi2String,
) -> fmi2Status {
    no_status(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_uris_become_paths() {
        assert_eq!(
            path_from_uri("file:///tmp/fmu%20x/resources"),
            Some(PathBuf::from("/tmp/fmu x/resources"))
        );
        assert_eq!(path_from_uri("file:/a/b"), Some(PathBuf::from("/a/b")));
        assert_eq!(path_from_uri("http://x/y"), None);
    }
}
