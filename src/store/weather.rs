//! Weather locations and the days of weather submitted for them, under their owner.

use chrono::NaiveDate;
use sqlx::Row;

use super::{Store, StoreResult, Weather, decode, encode};
use crate::domain::owner::Owner;
use crate::domain::weather::{SubmittedWeather, WeatherKind, WeatherLocation};

fn location_of_row(r: &sqlx::any::AnyRow) -> StoreResult<WeatherLocation> {
    Ok(WeatherLocation {
        name: r.try_get("name")?,
        latitude_deg: r.try_get("latitude_deg")?,
        longitude_deg: r.try_get("longitude_deg")?,
        time_zone: r.try_get("time_zone")?,
        shipped: false,
        updated_at: r.try_get("updated_at")?,
    })
}

fn kind_of(text: &str) -> StoreResult<WeatherKind> {
    WeatherKind::parse(text).map_err(|e| sqlx::Error::Decode(e.into()))
}

#[async_trait::async_trait]
impl Weather for Store {
    async fn put_weather_location(&self, owner: &Owner, l: &WeatherLocation) -> StoreResult<bool> {
        let mut tx = self.write_tx().await?;
        let existed: Option<i64> =
            sqlx::query_scalar("SELECT 1 FROM weather_locations WHERE owner = $1 AND name = $2")
                .bind(owner.as_str())
                .bind(&l.name)
                .fetch_optional(&mut *tx)
                .await?;
        sqlx::query(
            "INSERT INTO weather_locations (owner, name, latitude_deg, longitude_deg, time_zone, created_at, updated_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7)
             ON CONFLICT (owner, name) DO UPDATE SET latitude_deg = excluded.latitude_deg,
                 longitude_deg = excluded.longitude_deg, time_zone = excluded.time_zone,
                 updated_at = excluded.updated_at",
        )
        .bind(owner.as_str())
        .bind(&l.name)
        .bind(l.latitude_deg)
        .bind(l.longitude_deg)
        .bind(&l.time_zone)
        .bind(&l.updated_at)
        .bind(&l.updated_at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(existed.is_none())
    }

    async fn weather_location(
        &self,
        owner: &Owner,
        name: &str,
    ) -> StoreResult<Option<WeatherLocation>> {
        sqlx::query(
            "SELECT name, latitude_deg, longitude_deg, time_zone, updated_at FROM weather_locations
             WHERE owner = $1 AND name = $2",
        )
        .bind(owner.as_str())
        .bind(name)
        .fetch_optional(&self.pool)
        .await?
        .as_ref()
        .map(location_of_row)
        .transpose()
    }

    async fn weather_locations(&self, owner: &Owner) -> StoreResult<Vec<WeatherLocation>> {
        sqlx::query(
            "SELECT name, latitude_deg, longitude_deg, time_zone, updated_at FROM weather_locations
             WHERE owner = $1 ORDER BY name",
        )
        .bind(owner.as_str())
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(location_of_row)
        .collect()
    }

    async fn put_weather(&self, owner: &Owner, w: &SubmittedWeather) -> StoreResult<bool> {
        let mut tx = self.write_tx().await?;
        let existed: Option<i64> = sqlx::query_scalar(
            "SELECT 1 FROM weather_days WHERE owner = $1 AND location = $2 AND date = $3 AND kind = $4",
        )
        .bind(owner.as_str())
        .bind(&w.location)
        .bind(w.date.to_string())
        .bind(w.kind.as_str())
        .fetch_optional(&mut *tx)
        .await?;
        sqlx::query(
            "INSERT INTO weather_days (owner, location, date, kind, hours, created_at, updated_at)
             VALUES ($1, $2, $3, $4, $5, $6, $7)
             ON CONFLICT (owner, location, date, kind) DO UPDATE SET hours = excluded.hours,
                 updated_at = excluded.updated_at",
        )
        .bind(owner.as_str())
        .bind(&w.location)
        .bind(w.date.to_string())
        .bind(w.kind.as_str())
        .bind(encode(&w.hours)?)
        .bind(&w.updated_at)
        .bind(&w.updated_at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(existed.is_none())
    }

    async fn submitted_weather(
        &self,
        owner: &Owner,
        location: &str,
        (first, last): (NaiveDate, NaiveDate),
    ) -> StoreResult<Vec<SubmittedWeather>> {
        let rows = sqlx::query(
            "SELECT location, date, kind, hours, updated_at FROM weather_days
             WHERE owner = $1 AND location = $2 AND date BETWEEN $3 AND $4 ORDER BY date, kind",
        )
        .bind(owner.as_str())
        .bind(location)
        .bind(first.to_string())
        .bind(last.to_string())
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let date: String = r.try_get("date")?;
                let kind: String = r.try_get("kind")?;
                Ok(SubmittedWeather {
                    location: r.try_get("location")?,
                    date: date
                        .parse()
                        .map_err(|e: chrono::ParseError| sqlx::Error::Decode(e.into()))?,
                    kind: kind_of(&kind)?,
                    hours: decode(r.try_get("hours")?)?,
                    updated_at: r.try_get("updated_at")?,
                })
            })
            .collect()
    }
}
