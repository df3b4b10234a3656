//! The controllers' action space, `MultiDiscrete([7, 11])` (SPEC §3), and its mapping to the
//! plant's inputs.

use serde::Serialize;

/// Number of heating-curve offset choices (offset −3..+3 steps).
pub const OFFSET_CHOICES: u8 = 7;
/// Number of pump-modulation choices (0.0..1.0 in steps of 0.1).
pub const PUMP_CHOICES: u8 = 11;

/// One action: an index into each of the two discrete sub-spaces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct Action {
    offset_index: u8,
    pump_index: u8,
}

/// An action index outside its sub-space.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("action `{field}` index {index} is outside 0..{choices}")]
pub struct ActionError {
    pub field: &'static str,
    pub index: i64,
    pub choices: u8,
}

impl Action {
    pub fn new(offset_index: i64, pump_index: i64) -> Result<Self, ActionError> {
        let check = |field, index: i64, choices: u8| {
            if (0..choices as i64).contains(&index) {
                Ok(index as u8)
            } else {
                Err(ActionError {
                    field,
                    index,
                    choices,
                })
            }
        };
        Ok(Self {
            offset_index: check("offset", offset_index, OFFSET_CHOICES)?,
            pump_index: check("pump", pump_index, PUMP_CHOICES)?,
        })
    }

    /// The action with a given heating-curve offset (−3..+3 steps) and pump modulation in tenths.
    pub fn from_offset_and_tenths(offset_steps: i32, pump_tenths: u8) -> Result<Self, ActionError> {
        Self::new(offset_steps as i64 + 3, pump_tenths as i64)
    }

    pub fn offset_index(self) -> u8 {
        self.offset_index
    }

    pub fn pump_index(self) -> u8 {
        self.pump_index
    }

    /// Heating-curve offset in steps, −3..+3.
    pub fn offset_steps(self) -> i32 {
        self.offset_index as i32 - 3
    }

    /// Circulation-pump modulation, 0.0..1.0.
    pub fn pump_modulation(self) -> f64 {
        self.pump_index as f64 / 10.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn maps_indices_to_plant_values() {
        let a = Action::new(0, 10).unwrap();
        assert_eq!((a.offset_steps(), a.pump_modulation()), (-3, 1.0));
        let b = Action::new(6, 3).unwrap();
        assert_eq!((b.offset_steps(), b.pump_modulation()), (3, 0.3));
        assert!(Action::new(7, 0).is_err());
        assert!(Action::new(0, 11).is_err());
        assert!(Action::new(-1, 0).is_err());
    }
}
