//! Token buckets by key: the per-account limit of the JSON API and the per-sender limit of the
//! UFTP endpoint. In memory, per process: a replica limits what reaches it (documented in
//! docs/api.md), and a restart refills every bucket.

use std::collections::HashMap;
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// A token bucket's shape: refilled at `per_second`, holding at most `burst`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateLimit {
    pub per_second: f64,
    pub burst: f64,
}

struct Bucket {
    tokens: f64,
    at: Instant,
}

/// The buckets of every key seen, each starting full.
pub struct KeyedBuckets {
    limit: RateLimit,
    buckets: Mutex<HashMap<String, Bucket>>,
}

/// Keys whose buckets are kept before the full ones are dropped (a full bucket is the same as
/// none), so a stream of new keys cannot grow the table without bound.
const MAX_KEYS: usize = 4096;

impl KeyedBuckets {
    pub fn new(limit: RateLimit) -> Self {
        Self {
            limit,
            buckets: Mutex::new(HashMap::new()),
        }
    }

    pub fn limit(&self) -> RateLimit {
        self.limit
    }

    /// Takes one token of `key`'s bucket, or says how long until one is there.
    pub fn take(&self, key: &str) -> Result<(), Duration> {
        let RateLimit { per_second, burst } = self.limit;
        let mut buckets = self.buckets.lock().unwrap_or_else(|p| p.into_inner());
        let now = Instant::now();
        let refilled = |b: &Bucket| {
            (b.tokens + now.duration_since(b.at).as_secs_f64() * per_second).min(burst)
        };
        if buckets.len() >= MAX_KEYS && !buckets.contains_key(key) {
            buckets.retain(|_, b| refilled(b) < burst);
        }
        let b = buckets.entry(key.to_owned()).or_insert(Bucket {
            tokens: burst,
            at: now,
        });
        b.tokens = refilled(b);
        b.at = now;
        if b.tokens >= 1.0 {
            b.tokens -= 1.0;
            Ok(())
        } else if per_second > 0.0 {
            Err(Duration::from_secs_f64((1.0 - b.tokens) / per_second))
        } else {
            Err(Duration::MAX)
        }
    }
}

/// Whole seconds for a `Retry-After` header: at least one, rounded up.
pub fn retry_after_secs(wait: Duration) -> u64 {
    wait.as_secs()
        .saturating_add(u64::from(wait.subsec_nanos() > 0))
        .max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bucket_admits_its_burst_then_says_when_the_next_token_comes() {
        let buckets = KeyedBuckets::new(RateLimit {
            per_second: 0.5,
            burst: 3.0,
        });
        for _ in 0..3 {
            assert_eq!(buckets.take("a"), Ok(()));
        }
        let wait = buckets.take("a").unwrap_err();
        assert!(
            wait > Duration::from_millis(1900) && wait <= Duration::from_secs(2),
            "{wait:?}"
        );
        assert_eq!(retry_after_secs(wait), 2);
        assert_eq!(buckets.take("b"), Ok(()), "buckets are per key");
    }

    #[test]
    fn new_keys_beyond_the_table_drop_only_full_buckets() {
        let buckets = KeyedBuckets::new(RateLimit {
            per_second: 0.0,
            burst: 1.0,
        });
        assert_eq!(buckets.take("spent"), Ok(()));
        for n in 0..(2 * MAX_KEYS) {
            // Each new key spends its only token and its bucket stays empty: none of them is
            // full, so none is dropped, and the spent one is still there.
            let _ = buckets.take(&format!("k{n}"));
        }
        assert!(
            buckets.take("spent").is_err(),
            "a spent bucket is never forgotten"
        );
    }
}
