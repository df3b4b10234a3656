//! Registering and reading buildings.

use std::collections::BTreeMap;

use heatflex_env::GuardSettings;
use heatflex_house::HouseParams;

use super::{ServiceError, ServiceResult, Services, new_id, now_text};
use crate::domain::records::{Building, DEFAULT_COMFORT_BAND_C};
use crate::domain::{EntityAddress, Owner, signals, time};
use crate::store::{Assignment, BuildingInsert};

/// The time zone of a building registered without one.
pub const DEFAULT_TIME_ZONE: &str = "Europe/Stockholm";

/// A building to register.
#[derive(Debug, Clone)]
pub struct NewBuilding {
    pub name: String,
    pub congestion_point: String,
    pub time_zone: Option<String>,
    /// `SE1`..`SE4` (default `SE3`).
    pub bidding_zone: Option<String>,
    /// Overrides of house parameters by name, checked against their physical ranges.
    pub parameters: BTreeMap<String, f64>,
    pub settings: BuildingSettings,
}

/// What a household chooses for its building: the policy that runs its heat pump and the comfort
/// band it accepts while delivering flexibility. Unset fields keep their value (at registration:
/// the defaults).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct BuildingSettings {
    pub policy: Option<String>,
    /// The weather location its twin reads (`domain::weather`).
    pub weather_location: Option<String>,
    pub comfort_min_c: Option<f64>,
    pub comfort_max_c: Option<f64>,
    /// Its metering point's id (checked as a [`crate::domain::metering::Gsrn`]).
    pub ean: Option<String>,
}

/// The delivery guard of a building's options: its comfort band.
pub(super) fn guard_settings(building: &Building) -> GuardSettings {
    GuardSettings {
        comfort_min_c: building.comfort_min_c,
        comfort_max_c: building.comfort_max_c,
        ..GuardSettings::default()
    }
}

/// The lowest and highest comfort band edges accepted (°C): a heated home, not a sauna.
const COMFORT_LIMITS_C: (f64, f64) = (15.0, 26.0);

impl Services {
    /// Registers a building: its name, congestion point, time zone and house parameters. Its
    /// congestion point must be assigned to the account ([`Services::assign_congestion_point`]);
    /// with `claim` (the installation operator registering), a free one is assigned at once.
    pub async fn register_building(
        &self,
        owner: &Owner,
        claim: bool,
        body: NewBuilding,
    ) -> ServiceResult<Building> {
        if body.name.trim().is_empty() || body.name.len() > 200 {
            return Err(ServiceError::invalid(
                "name",
                "`name` must be 1..200 characters",
            ));
        }
        let congestion_point: EntityAddress =
            body.congestion_point
                .parse()
                .map_err(|e: crate::domain::ParseError| {
                    ServiceError::invalid("congestion_point", e.to_string())
                })?;
        let time_zone = body
            .time_zone
            .clone()
            .unwrap_or_else(|| DEFAULT_TIME_ZONE.into());
        if time::parse_time_zone(&time_zone).is_none() {
            return Err(ServiceError::invalid(
                "time_zone",
                format!("time zone `{time_zone}` is not supported"),
            ));
        }
        let bidding_zone = body
            .bidding_zone
            .clone()
            .unwrap_or_else(|| signals::DEFAULT_BIDDING_ZONE.into());
        signals::check_zone(&bidding_zone)
            .map_err(|e| ServiceError::invalid("bidding_zone", e.detail))?;
        let mut params = HouseParams::default();
        for (name, value) in &body.parameters {
            params
                .set(name, *value)
                .map_err(|e| ServiceError::invalid(format!("parameters.{name}"), e.to_string()))?;
        }
        params.validate().map_err(|e| {
            ServiceError::invalid(format!("parameters.{}", e.field()), e.to_string())
        })?;
        let mut building = Building {
            id: new_id(),
            name: body.name.trim().to_owned(),
            congestion_point: congestion_point.to_string(),
            time_zone,
            bidding_zone,
            weather_location: crate::domain::weather::SHIPPED_LOCATION.to_owned(),
            parameters: HouseParams::NAMES
                .iter()
                .map(|n| (n.to_string(), params.get(n).unwrap_or_default()))
                .collect(),
            overrides: body.parameters,
            policy: None,
            comfort_min_c: DEFAULT_COMFORT_BAND_C.0,
            comfort_max_c: DEFAULT_COMFORT_BAND_C.1,
            ean: None,
            created_at: now_text(),
        };
        self.apply_settings(&mut building, &body.settings)?;
        self.apply_weather_location(owner, &mut building, &body.settings)
            .await?;
        self.apply_ean(owner, &mut building, &body.settings).await?;
        match self.db.insert_building(owner, &building, claim).await? {
            BuildingInsert::Inserted => Ok(building),
            BuildingInsert::AnotherAccounts => Err(ServiceError::conflict(
                Some("congestion_point"),
                format!(
                    "congestion point {} is served by another account: a DSO's FlexRequest for a congestion point reaches one account",
                    building.congestion_point
                ),
            )),
            BuildingInsert::NotAssigned => Err(ServiceError::conflict(
                Some("congestion_point"),
                format!(
                    "congestion point {point} is not assigned to account `{}`: the installation operator assigns it (PUT /v1/congestion-points/{point} with {{\"account\": \"{}\"}})",
                    owner.as_str(),
                    owner.as_str(),
                    point = building.congestion_point,
                ),
            )),
        }
    }

    /// Changes a building's policy or comfort band.
    pub async fn change_building_settings(
        &self,
        owner: &Owner,
        id: &str,
        settings: BuildingSettings,
    ) -> ServiceResult<Building> {
        let mut building = self.building(owner, id, None).await?;
        self.apply_settings(&mut building, &settings)?;
        self.apply_weather_location(owner, &mut building, &settings)
            .await?;
        self.apply_ean(owner, &mut building, &settings).await?;
        if !self.db.update_building_settings(owner, &building).await? {
            return Err(ServiceError::not_found("building", id, None));
        }
        Ok(building)
    }

    /// A metering point id is a GSRN, and one building's within the account (the store's unique
    /// index backs this check against a concurrent registration).
    async fn apply_ean(
        &self,
        owner: &Owner,
        b: &mut Building,
        s: &BuildingSettings,
    ) -> ServiceResult<()> {
        let Some(ean) = &s.ean else {
            return Ok(());
        };
        let ean: crate::domain::metering::Gsrn = ean
            .parse()
            .map_err(|e: String| ServiceError::invalid("ean", e))?;
        if let Some(other) = self.db.building_by_ean(owner, ean.as_str()).await?
            && other != b.id
        {
            return Err(ServiceError::conflict(
                Some("ean"),
                format!("metering point {ean} is building {other}'s"),
            ));
        }
        b.ean = Some(ean.to_string());
        Ok(())
    }

    async fn apply_weather_location(
        &self,
        owner: &Owner,
        b: &mut Building,
        s: &BuildingSettings,
    ) -> ServiceResult<()> {
        if let Some(name) = &s.weather_location {
            if self.find_weather_location(owner, name).await?.is_none() {
                return Err(ServiceError::invalid(
                    "weather_location",
                    format!(
                        "weather location `{name}` is not known (PUT /v1/weather-locations/{name} first)"
                    ),
                ));
            }
            b.weather_location = name.clone();
        }
        Ok(())
    }

    fn apply_settings(&self, b: &mut Building, s: &BuildingSettings) -> ServiceResult<()> {
        if let Some(policy) = &s.policy {
            let answering = self.answering_controllers();
            if !answering.contains(policy) {
                return Err(ServiceError::invalid(
                    "policy",
                    format!(
                        "`{policy}` cannot answer flexibility requests (available: {})",
                        answering.join(", ")
                    ),
                ));
            }
            b.policy = Some(policy.clone());
        }
        let (lo, hi) = COMFORT_LIMITS_C;
        for (field, value, slot) in [
            ("comfort_min_c", s.comfort_min_c, &mut b.comfort_min_c),
            ("comfort_max_c", s.comfort_max_c, &mut b.comfort_max_c),
        ] {
            if let Some(v) = value {
                if !v.is_finite() || !(lo..=hi).contains(&v) {
                    return Err(ServiceError::invalid(
                        field,
                        format!("`{field}` must be {lo}..{hi} °C, got {v}"),
                    ));
                }
                *slot = v;
            }
        }
        if b.comfort_max_c - b.comfort_min_c < 1.0 {
            return Err(ServiceError::invalid(
                "comfort_max_c",
                format!(
                    "the comfort band {}–{} °C must be at least 1 K wide",
                    b.comfort_min_c, b.comfort_max_c
                ),
            ));
        }
        Ok(())
    }

    /// The policy that runs a building's heat pump: its own choice, else the first flexibility
    /// policy installed.
    pub(super) fn policy_of(&self, building: &Building) -> ServiceResult<String> {
        match &building.policy {
            Some(p) => Ok(p.clone()),
            None => self.flex_policies().into_iter().next().ok_or_else(|| {
                ServiceError::conflict(None, "no flexibility policies are installed")
            }),
        }
    }

    /// A building by id; `field` names the request field that referred to it, if any.
    pub async fn building(
        &self,
        owner: &Owner,
        id: &str,
        field: Option<&str>,
    ) -> ServiceResult<Building> {
        self.db
            .building(owner, id)
            .await?
            .ok_or_else(|| ServiceError::not_found("building", id, field))
    }

    /// A page of buildings in registration order, and how many there are.
    pub async fn buildings(
        &self,
        owner: &Owner,
        limit: Option<i64>,
        offset: Option<i64>,
    ) -> ServiceResult<(Vec<Building>, i64, i64, i64)> {
        let (limit, offset) = super::page(limit, offset, 20, 100)?;
        let (items, total) = self.db.buildings(owner, limit, offset).await?;
        Ok((items, total, limit, offset))
    }
}

impl Services {
    /// Assigns a congestion point to an account (the installation operator's approval of its
    /// claim): when it was assigned, and `true` when that is now. A point already another
    /// account's is a conflict.
    pub async fn assign_congestion_point(
        &self,
        congestion_point: &str,
        account: &str,
    ) -> ServiceResult<(String, bool)> {
        let point: EntityAddress =
            congestion_point
                .parse()
                .map_err(|e: crate::domain::ParseError| {
                    ServiceError::invalid("entity_address", e.to_string())
                })?;
        let owner = Owner::parse(account).map_err(|e| ServiceError::invalid("account", e))?;
        if !self.db.accounts().await?.iter().any(|(a, _)| a == &owner) {
            return Err(ServiceError::invalid(
                "account",
                format!("there is no account `{account}` (heatflex accounts create)"),
            ));
        }
        match self
            .db
            .assign_congestion_point(point.as_str(), &owner)
            .await?
        {
            Assignment::Assigned(at) => Ok((at, true)),
            Assignment::Unchanged(at) => Ok((at, false)),
            Assignment::AnotherAccounts(other) => Err(ServiceError::conflict(
                Some("account"),
                format!("congestion point {point} is assigned to account `{other}`"),
            )),
        }
    }

    /// Every assigned congestion point: (point, account, when).
    pub async fn congestion_point_claims(&self) -> ServiceResult<Vec<(String, String, String)>> {
        Ok(self.db.congestion_point_claims().await?)
    }
}
