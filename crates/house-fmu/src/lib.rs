//! The heatflex reference house as an FMI 2.0 co-simulation FMU: the native model of
//! `heatflex-house` behind the 34 `fmi2*` functions, with a generated `modelDescription.xml`.
//! The FMU reads its weather from `resources/weather.epw`; its time axis is the heatflex
//! simulation calendar (seconds since 2024-01-01T00:00+01:00).

pub mod description;
pub mod fmi2;
