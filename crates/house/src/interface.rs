//! The plant's signals as an FMU shows them: the two inputs and the measured outputs, with their
//! FMU variable names, units and the `Measurements` field each one fills. The FMU wrapper and the
//! FMU plant both read this table, so the names exist once.

use crate::plant::Measurements;

/// The `hpSet` input: supply-temperature setpoint (degC).
pub const HP_SET: &str = "hpSet";
/// The `loaCirPumMod` input: circulation-pump modulation (0..1).
pub const PUMP_MODULATION: &str = "loaCirPumMod";

/// One measured output of the plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Output {
    Indoor,
    Tank,
    Supply,
    Return,
    Outdoor,
    Ghi,
    HpElectricPower,
    PumpElectricPower,
    HpHeat,
    LoadHeat,
    HpOnFraction,
    Cop,
    CarnotCop,
    HpElectricEnergy,
    LoadHeatEnergy,
}

impl Output {
    pub const ALL: [Output; 15] = [
        Output::Indoor,
        Output::Tank,
        Output::Supply,
        Output::Return,
        Output::Outdoor,
        Output::Ghi,
        Output::HpElectricPower,
        Output::PumpElectricPower,
        Output::HpHeat,
        Output::LoadHeat,
        Output::HpOnFraction,
        Output::Cop,
        Output::CarnotCop,
        Output::HpElectricEnergy,
        Output::LoadHeatEnergy,
    ];

    /// Name of the variable in heatflex's own FMU.
    pub fn fmu_name(self) -> &'static str {
        match self {
            Output::Indoor => "indoorTemperature",
            Output::Tank => "tankTemperature",
            Output::Supply => "supplyTemperature",
            Output::Return => "returnTemperature",
            Output::Outdoor => "outdoorTemperature",
            Output::Ghi => "globalHorizontalIrradiance",
            Output::HpElectricPower => "heatPumpElectricPower",
            Output::PumpElectricPower => "pumpElectricPower",
            Output::HpHeat => "heatPumpHeat",
            Output::LoadHeat => "loadHeat",
            Output::HpOnFraction => "heatPumpOnFraction",
            Output::Cop => "cop",
            Output::CarnotCop => "carnotCop",
            Output::HpElectricEnergy => "electricEnergy",
            Output::LoadHeatEnergy => "loadHeatEnergy",
        }
    }

    /// The role's key in a variable map: the `Measurements` field it fills.
    pub fn role(self) -> &'static str {
        match self {
            Output::Indoor => "indoor_c",
            Output::Tank => "tank_c",
            Output::Supply => "supply_c",
            Output::Return => "return_c",
            Output::Outdoor => "outdoor_c",
            Output::Ghi => "ghi_w_m2",
            Output::HpElectricPower => "hp_electric_w",
            Output::PumpElectricPower => "pump_electric_w",
            Output::HpHeat => "hp_heat_w",
            Output::LoadHeat => "load_heat_w",
            Output::HpOnFraction => "hp_on_fraction",
            Output::Cop => "cop",
            Output::CarnotCop => "carnot_cop",
            Output::HpElectricEnergy => "hp_electric_energy_j",
            Output::LoadHeatEnergy => "load_heat_energy_j",
        }
    }

    /// The unit of the `Measurements` field (FMI unit names).
    pub fn unit(self) -> &'static str {
        match self {
            Output::Indoor | Output::Tank | Output::Supply | Output::Return | Output::Outdoor => {
                "degC"
            }
            Output::Ghi => "W/m2",
            Output::HpElectricPower
            | Output::PumpElectricPower
            | Output::HpHeat
            | Output::LoadHeat => "W",
            Output::HpOnFraction | Output::Cop | Output::CarnotCop => "1",
            Output::HpElectricEnergy | Output::LoadHeatEnergy => "J",
        }
    }

    pub fn description(self) -> &'static str {
        match self {
            Output::Indoor => "Indoor temperature at the end of the step",
            Output::Tank => "Buffer tank temperature at the end of the step",
            Output::Supply => "Radiator supply temperature at the end of the step",
            Output::Return => "Radiator return temperature at the end of the step",
            Output::Outdoor => "Outdoor dry-bulb temperature at the end of the step",
            Output::Ghi => "Global horizontal irradiance during the step",
            Output::HpElectricPower => "Heat-pump electric power, mean over the last step",
            Output::PumpElectricPower => "Circulation-pump electric power during the last step",
            Output::HpHeat => "Heat from the heat pump to the tank, mean over the last step",
            Output::LoadHeat => "Heat supplied to the load (radiator), mean over the last step",
            Output::HpOnFraction => "Share of the last step with the compressor running",
            Output::Cop => "Coefficient of performance over the last step (0 when off)",
            Output::CarnotCop => "Carnot COP of the condenser and source water streams",
            Output::HpElectricEnergy => "Cumulative heat-pump electric energy",
            Output::LoadHeatEnergy => "Cumulative heat supplied to the load",
        }
    }

    pub fn from_role(role: &str) -> Option<Output> {
        Output::ALL.into_iter().find(|o| o.role() == role)
    }

    /// The output's value in a set of measurements.
    pub fn get(self, m: &Measurements) -> f64 {
        match self {
            Output::Indoor => m.indoor_c,
            Output::Tank => m.tank_c,
            Output::Supply => m.supply_c,
            Output::Return => m.return_c,
            Output::Outdoor => m.outdoor_c,
            Output::Ghi => m.ghi_w_m2,
            Output::HpElectricPower => m.hp_electric_w,
            Output::PumpElectricPower => m.pump_electric_w,
            Output::HpHeat => m.hp_heat_w,
            Output::LoadHeat => m.load_heat_w,
            Output::HpOnFraction => m.hp_on_fraction,
            Output::Cop => m.cop,
            Output::CarnotCop => m.carnot_cop,
            Output::HpElectricEnergy => m.hp_electric_energy_j,
            Output::LoadHeatEnergy => m.load_heat_energy_j,
        }
    }

    /// Sets the output's field in a set of measurements.
    pub fn set(self, m: &mut Measurements, v: f64) {
        let field = match self {
            Output::Indoor => &mut m.indoor_c,
            Output::Tank => &mut m.tank_c,
            Output::Supply => &mut m.supply_c,
            Output::Return => &mut m.return_c,
            Output::Outdoor => &mut m.outdoor_c,
            Output::Ghi => &mut m.ghi_w_m2,
            Output::HpElectricPower => &mut m.hp_electric_w,
            Output::PumpElectricPower => &mut m.pump_electric_w,
            Output::HpHeat => &mut m.hp_heat_w,
            Output::LoadHeat => &mut m.load_heat_w,
            Output::HpOnFraction => &mut m.hp_on_fraction,
            Output::Cop => &mut m.cop,
            Output::CarnotCop => &mut m.carnot_cop,
            Output::HpElectricEnergy => &mut m.hp_electric_energy_j,
            Output::LoadHeatEnergy => &mut m.load_heat_energy_j,
        };
        *field = v;
    }
}

/// FMI unit of a house parameter, read from its name's unit suffix.
pub fn parameter_unit(name: &str) -> &'static str {
    const SUFFIXES: [(&str, &str); 16] = [
        ("_j_per_m3_k", "J/(m3.K)"),
        ("_j_per_kg_k", "J/(kg.K)"),
        ("_kg_per_m3", "kg/m3"),
        ("_kg_per_s", "kg/s"),
        ("_w_per_m2", "W/m2"),
        ("_w_per_k", "W/K"),
        ("_j_per_k", "J/K"),
        ("_k_per_k", "K/K"),
        ("_per_h", "1/h"),
        ("_m2", "m2"),
        ("_m3", "m3"),
        ("_c", "degC"),
        ("_k", "K"),
        ("_w", "W"),
        ("_j", "J"),
        ("_s", "s"),
    ];
    SUFFIXES
        .iter()
        .find(|(suffix, _)| name.ends_with(suffix))
        .map(|(_, unit)| *unit)
        .unwrap_or("1")
}
