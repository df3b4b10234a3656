//! A map of bounded size, the oldest entry going first: what the per-process caches of twins and
//! options are made of. Each lookup is counted in the metrics under the cache part's name.

use std::collections::{HashMap, VecDeque};
use std::sync::Mutex;

/// A bounded map by key; the oldest entry goes first.
pub(crate) struct Bounded<V> {
    entries: Mutex<(HashMap<String, V>, VecDeque<String>)>,
    pub(crate) capacity: usize,
}

impl<V> std::fmt::Debug for Bounded<V> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Bounded")
            .field("len", &self.entries.lock().map_or(0, |e| e.0.len()))
            .field("capacity", &self.capacity)
            .finish()
    }
}

impl<V: Clone> Bounded<V> {
    pub(crate) fn with_capacity(capacity: usize) -> Self {
        Self {
            entries: Mutex::new((HashMap::new(), VecDeque::new())),
            capacity,
        }
    }

    pub(crate) fn get(&self, key: &str) -> Option<V> {
        self.entries.lock().ok()?.0.get(key).cloned()
    }

    /// [`Bounded::get`], counted as a hit or miss of the cache part `name` in the metrics.
    pub(crate) fn lookup(&self, key: &str, name: &'static str) -> Option<V> {
        let found = self.get(key);
        crate::telemetry::cache_lookup(name, found.is_some());
        found
    }

    pub(crate) fn put(&self, key: String, value: V) {
        if let Ok(mut guard) = self.entries.lock() {
            let (entries, order) = &mut *guard;
            if entries.insert(key.clone(), value).is_none() {
                order.push_back(key);
            }
            while order.len() > self.capacity {
                if let Some(old) = order.pop_front() {
                    entries.remove(&old);
                }
            }
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.entries.lock().map_or(0, |e| e.0.len())
    }
}
