//! The heatflex reference house: a lumped thermal model of a Swedish single-family house with a
//! 12 kW water-to-water heat pump, a 0.75 m³ buffer tank and a 7 kW radiator, and the real weather,
//! price and CO₂ series it runs against. No I/O happens inside a plant step.

pub mod calendar;
pub mod data;
pub mod interface;
pub mod params;
pub mod plant;
pub mod solar;
pub mod weather;

pub use params::{HouseParams, ParamError};
pub use plant::{
    CompressorTimers, EnergyLedger, Measurements, NativePlant, Plant, PlantError, PlantInput,
    full_speed_electric_power_w, heating_curve_c, nominal_electric_power_w, stored_heat_j,
};
pub use weather::{Dataset, GivenHour, HourSignal, Signals, WeatherSeries};
