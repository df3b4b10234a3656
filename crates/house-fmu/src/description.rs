//! The FMU's variables and its `modelDescription.xml`, generated from the same tables the binary
//! uses, so the description and the code cannot disagree.

use heatflex_house::HouseParams;
use heatflex_house::interface::{self, HP_SET, Output, PUMP_MODULATION};

/// `modelIdentifier`: the shared library's file name without extension.
pub const MODEL_IDENTIFIER: &str = "heatflex_house_fmu";
/// The weather file inside the FMU's `resources/` folder.
pub const WEATHER_RESOURCE: &str = "weather.epw";
/// Default communication step size (s), the study's.
pub const DEFAULT_STEP_S: f64 = 60.0;

/// Value reference of the `hpSet` input.
pub const VR_HP_SET: u32 = 0;
/// Value reference of the `loaCirPumMod` input.
pub const VR_PUMP: u32 = 1;
/// First value reference of the outputs (in `Output::ALL` order).
pub const VR_OUTPUT_BASE: u32 = 10;
/// First value reference of the parameters (in `HouseParams::NAMES` order).
pub const VR_PARAM_BASE: u32 = 100;

/// What a value reference designates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Var {
    HpSet,
    Pump,
    Output(Output),
    /// Index into `HouseParams::NAMES`.
    Param(usize),
}

/// Decodes a value reference.
pub fn variable(vr: u32) -> Option<Var> {
    match vr {
        VR_HP_SET => Some(Var::HpSet),
        VR_PUMP => Some(Var::Pump),
        v if (VR_OUTPUT_BASE..VR_OUTPUT_BASE + Output::ALL.len() as u32).contains(&v) => {
            Some(Var::Output(Output::ALL[(v - VR_OUTPUT_BASE) as usize]))
        }
        v if (VR_PARAM_BASE..VR_PARAM_BASE + HouseParams::NAMES.len() as u32).contains(&v) => {
            Some(Var::Param((v - VR_PARAM_BASE) as usize))
        }
        _ => None,
    }
}

/// Whether a parameter is an FMI Integer (the others are Real).
pub fn is_integer_param(name: &str) -> bool {
    name == "substeps_per_step"
}

/// The GUID: a hash of everything that defines the FMU's interface, formatted as a UUID, so that
/// a binary and a description from different builds refuse each other.
pub fn guid() -> String {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut feed = |s: &str| {
        for b in s.bytes().chain(std::iter::once(0)) {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    feed(env!("CARGO_PKG_VERSION"));
    feed(HP_SET);
    feed(PUMP_MODULATION);
    for o in Output::ALL {
        feed(o.fmu_name());
        feed(o.unit());
    }
    let defaults = HouseParams::default();
    for name in HouseParams::NAMES {
        feed(name);
        feed(&format!("{:e}", defaults.get(name).unwrap_or(f64::NAN)));
    }
    let a = h;
    let b = h.rotate_left(29) ^ 0x9e37_79b9_7f4a_7c15;
    format!(
        "{{{:08x}-{:04x}-{:04x}-{:04x}-{:012x}}}",
        (a >> 32) as u32,
        (a >> 16) as u16,
        a as u16,
        (b >> 48) as u16,
        b & 0xffff_ffff_ffff
    )
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// FMI unit definitions with their SI base-unit exponents (kg, m, s, K) and offset.
fn unit_definition(unit: &str) -> String {
    let (kg, m, s, k, offset): (i32, i32, i32, i32, f64) = match unit {
        "degC" => (0, 0, 0, 1, 273.15),
        "K" => (0, 0, 0, 1, 0.0),
        "W" => (1, 2, -3, 0, 0.0),
        "J" => (1, 2, -2, 0, 0.0),
        "W/m2" => (1, 0, -3, 0, 0.0),
        "W/K" => (1, 2, -3, -1, 0.0),
        "J/K" => (1, 2, -2, -1, 0.0),
        "J/(m3.K)" => (1, -1, -2, -1, 0.0),
        "J/(kg.K)" => (0, 2, -2, -1, 0.0),
        "kg/m3" => (1, -3, 0, 0, 0.0),
        "kg/s" => (1, 0, -1, 0, 0.0),
        "K/K" | "1" => (0, 0, 0, 0, 0.0),
        "1/h" => (0, 0, -1, 0, 0.0),
        "m2" => (0, 2, 0, 0, 0.0),
        "m3" => (0, 3, 0, 0, 0.0),
        "s" => (0, 0, 1, 0, 0.0),
        _ => (0, 0, 0, 0, 0.0),
    };
    let mut attrs = String::new();
    for (name, e) in [("kg", kg), ("m", m), ("s", s), ("K", k)] {
        if e != 0 {
            attrs.push_str(&format!(" {name}=\"{e}\""));
        }
    }
    // 1/h is 1/3600 s⁻¹.
    if unit == "1/h" {
        attrs.push_str(" factor=\"0.0002777777777777778\"");
    }
    if offset != 0.0 {
        attrs.push_str(&format!(" offset=\"{offset}\""));
    }
    format!(
        "    <Unit name=\"{}\"><BaseUnit{attrs}/></Unit>\n",
        escape(unit)
    )
}

/// The complete `modelDescription.xml`.
pub fn model_description_xml() -> String {
    let defaults = HouseParams::default();
    let mut units: Vec<&str> = vec!["degC", "1"];
    let mut vars = String::new();
    let mut outputs = Vec::new();
    let mut index = 0;
    let mut push = |xml: String| {
        vars.push_str(&xml);
        index += 1;
        index
    };

    push(format!(
        "    <ScalarVariable name=\"{HP_SET}\" valueReference=\"{VR_HP_SET}\" causality=\"input\" variability=\"continuous\" description=\"Supply-temperature setpoint of the heat pump\">\n      <Real unit=\"degC\" start=\"40\" min=\"0\" max=\"100\"/>\n    </ScalarVariable>\n"
    ));
    push(format!(
        "    <ScalarVariable name=\"{PUMP_MODULATION}\" valueReference=\"{VR_PUMP}\" causality=\"input\" variability=\"continuous\" description=\"Load-side circulation pump modulation\">\n      <Real unit=\"1\" start=\"0\" min=\"0\" max=\"1\"/>\n    </ScalarVariable>\n"
    ));
    for (i, o) in Output::ALL.into_iter().enumerate() {
        if !units.contains(&o.unit()) {
            units.push(o.unit());
        }
        let idx = push(format!(
            "    <ScalarVariable name=\"{}\" valueReference=\"{}\" causality=\"output\" variability=\"continuous\" initial=\"calculated\" description=\"{}\">\n      <Real unit=\"{}\"/>\n    </ScalarVariable>\n",
            o.fmu_name(),
            VR_OUTPUT_BASE + i as u32,
            escape(o.description()),
            o.unit()
        ));
        outputs.push(idx);
    }
    for (i, name) in HouseParams::NAMES.iter().enumerate() {
        let vr = VR_PARAM_BASE + i as u32;
        let value = defaults.get(name).unwrap_or(0.0);
        let (lo, hi) = HouseParams::range(name).unwrap_or((f64::MIN, f64::MAX));
        let body = if is_integer_param(name) {
            format!(
                "      <Integer start=\"{}\" min=\"{}\" max=\"{}\"/>\n",
                value as i64, lo as i64, hi as i64
            )
        } else {
            let unit = interface::parameter_unit(name);
            if !units.contains(&unit) {
                units.push(unit);
            }
            format!(
                "      <Real unit=\"{unit}\" start=\"{value:?}\" min=\"{lo:?}\" max=\"{hi:?}\"/>\n"
            )
        };
        push(format!(
            "    <ScalarVariable name=\"{name}\" valueReference=\"{vr}\" causality=\"parameter\" variability=\"fixed\" initial=\"exact\" description=\"House parameter {name} (see the heatflex model documentation)\">\n{body}    </ScalarVariable>\n"
        ));
    }

    let unit_defs: String = units.iter().map(|u| unit_definition(u)).collect();
    let unknowns: String = outputs
        .iter()
        .map(|i| format!("      <Unknown index=\"{i}\"/>\n"))
        .collect();
    format!(
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="heatflex reference house"
  guid="{guid}"
  description="Lumped Swedish single-family house with a 12 kW water-to-water heat pump, 0.75 m3 buffer tank and 7 kW radiator; reads its weather from resources/{weather}; time is seconds on the heatflex simulation calendar (0 = 2024-01-01T00:00+01:00)"
  generationTool="heatflex {version}"
  version="{version}"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">
  <CoSimulation
    modelIdentifier="{id}"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="true"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false"/>
  <UnitDefinitions>
{unit_defs}  </UnitDefinitions>
  <DefaultExperiment startTime="0" stopTime="86400" stepSize="{step}"/>
  <ModelVariables>
{vars}  </ModelVariables>
  <ModelStructure>
    <Outputs>
{unknowns}    </Outputs>
    <InitialUnknowns>
{unknowns}    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
"#,
        guid = guid(),
        weather = WEATHER_RESOURCE,
        version = env!("CARGO_PKG_VERSION"),
        id = MODEL_IDENTIFIER,
        step = DEFAULT_STEP_S,
    )
}
