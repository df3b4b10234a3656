//! How much simulation runs at once, and for whom.
//! - **Cores.** Every twin run and picture takes one of the process's core permits, so the
//!   blocking threads never outnumber the cores. A free core goes to the accounts waiting for one
//!   in turn (round-robin), not first-come-first-served: an account alone uses every core, and
//!   a second account's work waits for at most one piece of the first's, however much of it is
//!   queued. A running evaluation job holds one core in a turn of its own. And an account
//!   that used a core within `keep_core_for` keeps one in reserve: no other account takes the
//!   last free core from it, so a tenant sending one request after another does not wait
//!   behind a flooder's piece of work each time (work-conserving again once it lapses).
//! - **Requests.** A request that simulates first takes one of its account's slots for its whole
//!   run: at most `per_account` of one account's requests are in flight and at most
//!   `queued_per_account` wait behind them, each at most `max_wait`. Beyond that the JSON API
//!   answers 503 with `Retry-After`, so a flood is refused instead of queued without bound.
//!
//! Work that was already accepted (a signed UFTP message answered with HTTP 200) waits for its
//! slot without a bound instead: it cannot be refused any more, and its sender is rate-limited.

use std::collections::{HashMap, VecDeque};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::time::Instant;

use tokio::sync::{OwnedSemaphorePermit, Semaphore, oneshot};

use super::{ServiceError, ServiceResult};
use crate::domain::Owner;

/// The bounds of simulation work (settings, shown in docs/api.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdmissionSettings {
    /// Simulations running at once in this process (default: its cores).
    pub cores: usize,
    /// Simulating requests of one account in flight at once (default: four per core).
    pub per_account: usize,
    /// Requests of one account waiting for a slot before the next gets 503.
    pub queued_per_account: usize,
    /// Longest wait for a slot before 503.
    pub max_wait: Duration,
    /// How long an account that used a core keeps one in reserve: while it does, no other
    /// account takes the process's last free core, so an account sending one request after
    /// another finds a core free instead of waiting behind a flooder's piece of work. (Costs
    /// the flooder at most one core for this long after the other account's last request.)
    pub keep_core_for: Duration,
}

impl Default for AdmissionSettings {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
        Self {
            cores,
            per_account: 4 * cores,
            queued_per_account: 4,
            max_wait: Duration::from_secs(10),
            keep_core_for: Duration::from_millis(500),
        }
    }
}

/// What `Retry-After` says when an account's queue is full (seconds): a FlexRequest on a large
/// congestion point takes about this long, so a slot is likely free again by then.
const RETRY_AFTER_S: u64 = 1;

struct AccountSlots {
    in_flight: Arc<Semaphore>,
    waiting: AtomicUsize,
}

/// The process's cores, handed out round-robin over the accounts waiting for one.
struct FairCores {
    state: Mutex<CoreQueue>,
    /// How long a turn that used a core keeps one in reserve ([`AdmissionSettings::keep_core_for`]).
    keep_core_for: Duration,
}

/// Whose turn a waiter waits in: an account's requests, or the evaluation jobs (one turn for all
/// of them: a job holds its core while it runs, and the workers are few).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Turn {
    Account(Owner),
    Jobs,
}

/// What the queue knows of a turn that has held a core lately.
struct Party {
    held: usize,
    last_seen: Instant,
}

#[derive(Default)]
struct CoreQueue {
    free: usize,
    /// The turns with waiters, in the order they are served next, each with its waiters.
    turns: VecDeque<(Turn, VecDeque<oneshot::Sender<CorePermit>>)>,
    /// The turns holding a core, or that asked for one within `keep_core_for`.
    parties: HashMap<Turn, Party>,
}

impl CoreQueue {
    /// Whether `turn` may take a free core now: its first core always; another only while a free
    /// core is left for every other turn that holds none but waits or was active lately.
    fn may_take(&self, turn: &Turn, now: Instant, keep: Duration) -> bool {
        if self.free == 0 {
            return false;
        }
        if self.parties.get(turn).is_none_or(|p| p.held == 0) {
            return true;
        }
        let waiting = |t: &Turn| self.turns.iter().any(|(w, _)| w == t);
        let kept = self
            .parties
            .iter()
            .filter(|(t, p)| {
                *t != turn && p.held == 0 && (now.duration_since(p.last_seen) < keep || waiting(t))
            })
            .count();
        self.free > kept
    }

    fn seen(&mut self, turn: &Turn, now: Instant) -> &mut Party {
        let party = self.parties.entry(turn.clone()).or_insert(Party {
            held: 0,
            last_seen: now,
        });
        party.last_seen = now;
        party
    }

    /// Takes a free core for `turn`.
    fn take(&mut self, turn: &Turn, now: Instant) {
        self.free -= 1;
        self.seen(turn, now).held += 1;
    }

    /// Hands free cores to waiters that may take them, in turn; returns whom to send them to.
    fn dispatch(
        &mut self,
        now: Instant,
        keep: Duration,
    ) -> Vec<(Turn, oneshot::Sender<CorePermit>)> {
        let mut grants = Vec::new();
        'cores: while self.free > 0 {
            for position in 0..self.turns.len() {
                let turn = self.turns[position].0.clone();
                if !self.may_take(&turn, now, keep) {
                    continue;
                }
                let waiters = &mut self.turns[position].1;
                let waiter = waiters.pop_front();
                let emptied = waiters.is_empty();
                // Served: the turn goes to the back of the line (or leaves it).
                let (turn, waiters) = self.turns.remove(position).expect("in range");
                if !emptied {
                    self.turns.push_back((turn.clone(), waiters));
                }
                match waiter {
                    Some(waiter) if !waiter.is_closed() => {
                        self.take(&turn, now);
                        grants.push((turn, waiter));
                    }
                    // A cancelled waiter: look again from the front.
                    _ => {}
                }
                continue 'cores;
            }
            break;
        }
        // Forget turns that hold nothing, wait for nothing and were not seen lately.
        let turns = &self.turns;
        self.parties.retain(|t, p| {
            p.held > 0
                || now.duration_since(p.last_seen) < keep
                || turns.iter().any(|(w, _)| w == t)
        });
        grants
    }
}

/// One core, held while one piece of CPU work runs; dropping it hands the core on.
pub struct CorePermit {
    cores: Arc<FairCores>,
    turn: Turn,
}

impl Drop for CorePermit {
    fn drop(&mut self) {
        FairCores::release(&self.cores, &self.turn);
    }
}

impl FairCores {
    fn new(cores: usize, keep_core_for: Duration) -> Arc<Self> {
        Arc::new(Self {
            state: Mutex::new(CoreQueue {
                free: cores.max(1),
                ..CoreQueue::default()
            }),
            keep_core_for,
        })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, CoreQueue> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    async fn acquire(self: &Arc<Self>, turn: Turn) -> ServiceResult<CorePermit> {
        let (receiver, grants) = {
            let mut queue = self.lock();
            let now = Instant::now();
            queue.seen(&turn, now);
            // Reservations may have lapsed since the last hand-over: serve the line first.
            let grants = queue.dispatch(now, self.keep_core_for);
            if queue.may_take(&turn, now, self.keep_core_for) {
                queue.take(&turn, now);
                drop(queue);
                self.send(grants);
                return Ok(CorePermit {
                    cores: Arc::clone(self),
                    turn,
                });
            }
            let (sender, receiver) = oneshot::channel();
            match queue.turns.iter_mut().find(|(t, _)| *t == turn) {
                Some((_, waiters)) => waiters.push_back(sender),
                None => queue.turns.push_back((turn, VecDeque::from([sender]))),
            }
            (receiver, grants)
        };
        self.send(grants);
        // A waiter dropped after its core was sent drops the permit with it, which hands the
        // core on: no core is lost to a cancelled request. A core kept in reserve is handed
        // over when its reservation lapses, by the first waiter to time out (nothing else
        // happens then).
        let mut receiver = receiver;
        if self.keep_core_for.is_zero() {
            return receiver.await.map_err(ServiceError::internal);
        }
        loop {
            match tokio::time::timeout(self.keep_core_for, &mut receiver).await {
                Ok(permit) => return permit.map_err(ServiceError::internal),
                Err(_) => {
                    let grants = self.lock().dispatch(Instant::now(), self.keep_core_for);
                    self.send(grants);
                }
            }
        }
    }

    /// Returns a core and hands free cores to the next turns that may take them.
    fn release(cores: &Arc<Self>, turn: &Turn) {
        let grants = {
            let mut queue = cores.lock();
            let now = Instant::now();
            queue.free += 1;
            queue.seen(turn, now).held -= 1;
            queue.dispatch(now, cores.keep_core_for)
        };
        cores.send(grants);
    }

    /// Sends granted cores, outside the lock: a waiter gone meanwhile returns its permit, whose
    /// drop hands the core on again.
    fn send(self: &Arc<Self>, grants: Vec<(Turn, oneshot::Sender<CorePermit>)>) {
        for (turn, waiter) in grants {
            let _ = waiter.send(CorePermit {
                cores: Arc::clone(self),
                turn,
            });
        }
    }
}

/// The semaphores of the process and of each account that has simulated.
pub struct Admission {
    settings: AdmissionSettings,
    cores: Arc<FairCores>,
    accounts: Mutex<HashMap<Owner, Arc<AccountSlots>>>,
}

/// An account's slot, held while its request simulates.
pub struct Ticket {
    _slot: OwnedSemaphorePermit,
}

/// Counts a waiter for as long as it waits (also when its request is dropped mid-wait).
struct Waiting<'a>(&'a AtomicUsize);

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

impl Admission {
    pub fn new(settings: AdmissionSettings) -> Self {
        Self {
            cores: FairCores::new(settings.cores, settings.keep_core_for),
            accounts: Mutex::new(HashMap::new()),
            settings,
        }
    }

    fn slots(&self, owner: &Owner) -> Arc<AccountSlots> {
        let mut accounts = self.accounts.lock().unwrap_or_else(|p| p.into_inner());
        // Accounts are authenticated (a token names one): the map holds at most one entry each.
        Arc::clone(accounts.entry(owner.clone()).or_insert_with(|| {
            Arc::new(AccountSlots {
                in_flight: Arc::new(Semaphore::new(self.settings.per_account.max(1))),
                waiting: AtomicUsize::new(0),
            })
        }))
    }

    /// A slot for a request of `owner`, or 503 when its queue is full or the wait too long.
    pub async fn admit(&self, owner: &Owner) -> ServiceResult<Ticket> {
        let slots = self.slots(owner);
        if let Ok(slot) = Arc::clone(&slots.in_flight).try_acquire_owned() {
            return Ok(Ticket { _slot: slot });
        }
        let busy = |why: String| ServiceError::Busy {
            detail: format!(
                "account `{}` has {} simulating requests in flight{why}; retry in {RETRY_AFTER_S} s",
                owner.as_str(),
                self.settings.per_account
            ),
            retry_after_s: RETRY_AFTER_S,
        };
        if slots.waiting.fetch_add(1, Ordering::AcqRel) >= self.settings.queued_per_account {
            slots.waiting.fetch_sub(1, Ordering::AcqRel);
            return Err(busy(format!(
                " and {} waiting (the most it may queue)",
                self.settings.queued_per_account
            )));
        }
        let _waiting = Waiting(&slots.waiting);
        match tokio::time::timeout(
            self.settings.max_wait,
            Arc::clone(&slots.in_flight).acquire_owned(),
        )
        .await
        {
            Ok(Ok(slot)) => Ok(Ticket { _slot: slot }),
            Ok(Err(closed)) => Err(ServiceError::internal(closed)),
            Err(_) => Err(busy(format!(
                ", and this one waited {} s for a slot",
                self.settings.max_wait.as_secs()
            ))),
        }
    }

    /// A slot for work of `owner` that was already accepted: waits as long as it takes.
    pub async fn wait(&self, owner: &Owner) -> ServiceResult<Ticket> {
        let slots = self.slots(owner);
        let slot = Arc::clone(&slots.in_flight)
            .acquire_owned()
            .await
            .map_err(ServiceError::internal)?;
        Ok(Ticket { _slot: slot })
    }

    /// One of the process's cores for one piece of `owner`'s CPU work, in its account's turn.
    pub(super) async fn core(&self, owner: &Owner) -> ServiceResult<CorePermit> {
        self.cores.acquire(Turn::Account(owner.clone())).await
    }

    /// One of the process's cores for an evaluation job, held while it runs, in the jobs' turn:
    /// a running job leaves the requests one core fewer instead of competing with them unseen.
    /// (A portfolio job with several threads still counts as one.)
    pub(super) async fn job_core(&self) -> ServiceResult<CorePermit> {
        self.cores.acquire(Turn::Jobs).await
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn admission(per_account: usize, queued: usize, wait_ms: u64) -> Admission {
        Admission::new(AdmissionSettings {
            cores: 1,
            per_account,
            queued_per_account: queued,
            max_wait: Duration::from_millis(wait_ms),
            keep_core_for: Duration::from_millis(500),
        })
    }

    #[tokio::test]
    async fn an_account_has_its_slots_queues_a_few_and_is_refused_beyond() {
        let a = Owner::parse("a").unwrap();
        let b = Owner::parse("b").unwrap();
        let admission = Arc::new(admission(1, 1, 5_000));
        let running = admission.admit(&a).await.unwrap();
        // The second of `a` waits for the first.
        let queued = {
            let admission = Arc::clone(&admission);
            let a = a.clone();
            tokio::spawn(async move { admission.admit(&a).await.map(|_| ()) })
        };
        tokio::time::sleep(Duration::from_millis(50)).await;
        // The third finds the queue full at once.
        match admission.admit(&a).await {
            Err(ServiceError::Busy {
                retry_after_s,
                detail,
            }) => {
                assert_eq!(retry_after_s, RETRY_AFTER_S);
                assert!(detail.contains("the most it may queue"), "{detail}");
            }
            other => panic!("expected Busy, got {:?}", other.map(|_| ())),
        }
        // Another account is not held up.
        admission.admit(&b).await.unwrap();
        drop(running);
        queued.await.unwrap().unwrap();
    }

    #[tokio::test]
    async fn a_wait_past_the_limit_is_refused_and_leaves_the_queue() {
        let a = Owner::parse("a").unwrap();
        let admission = admission(1, 1, 30);
        let _running = admission.admit(&a).await.unwrap();
        assert!(matches!(
            admission.admit(&a).await,
            Err(ServiceError::Busy { .. })
        ));
        // The timed-out waiter no longer counts: the next one may queue again.
        assert!(matches!(
            admission.admit(&a).await,
            Err(ServiceError::Busy { ref detail, .. }) if detail.contains("waited")
        ));
    }

    #[tokio::test]
    async fn a_free_core_goes_to_the_accounts_in_turn_and_a_cancelled_waiter_loses_none() {
        let (a, b) = (Owner::parse("a").unwrap(), Owner::parse("b").unwrap());
        let admission = Arc::new(admission(16, 0, 1_000));
        let held = admission.core(&a).await.unwrap();
        let served = Arc::new(Mutex::new(Vec::new()));
        let mut waiters = Vec::new();
        // Three pieces of `a` queue first, then one of `b`, then one of `a` that gives up.
        for (n, owner) in [(1, &a), (2, &a), (3, &a), (4, &b)] {
            let (admission, owner, served) =
                (Arc::clone(&admission), owner.clone(), Arc::clone(&served));
            waiters.push(tokio::spawn(async move {
                let _core = admission.core(&owner).await.unwrap();
                served.lock().unwrap().push(n);
                tokio::time::sleep(Duration::from_millis(5)).await;
            }));
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
        let gives_up = {
            let admission = Arc::clone(&admission);
            let a = a.clone();
            tokio::spawn(async move { admission.core(&a).await.map(|_| ()) })
        };
        tokio::time::sleep(Duration::from_millis(10)).await;
        gives_up.abort();
        drop(held);
        for w in waiters {
            w.await.unwrap();
        }
        // `b` is served after one piece of `a`, not after all three.
        assert_eq!(*served.lock().unwrap(), [1, 4, 2, 3]);
        // Every core came back: one is free again at once.
        let again = tokio::time::timeout(Duration::from_secs(1), admission.core(&b)).await;
        assert!(again.is_ok(), "a core was lost");
    }

    #[tokio::test(start_paused = true)]
    async fn a_core_is_kept_for_an_account_active_lately_and_handed_on_when_it_lapses() {
        let (a, b) = (Owner::parse("a").unwrap(), Owner::parse("b").unwrap());
        let admission = Arc::new(Admission::new(AdmissionSettings {
            cores: 2,
            ..admission(16, 0, 1_000).settings
        }));
        // `b` ran a piece a moment ago; `a` holds one core and asks for the second.
        drop(admission.core(&b).await.unwrap());
        let _first = admission.core(&a).await.unwrap();
        let second = {
            let (admission, a) = (Arc::clone(&admission), a.clone());
            tokio::spawn(async move {
                let core = admission.core(&a).await.unwrap();
                (Instant::now(), core)
            })
        };
        tokio::time::sleep(Duration::from_millis(100)).await;
        assert!(!second.is_finished(), "`a` took the core kept for `b`");
        // `b`'s next piece finds its core free at once.
        let asked = Instant::now();
        let b_core = admission.core(&b).await.unwrap();
        assert_eq!(asked.elapsed(), Duration::ZERO);
        drop(b_core);
        // Once `b` has been quiet for the reservation, `a` gets the core.
        let (granted, _core) = second.await.unwrap();
        let keep = admission.settings.keep_core_for;
        assert!(
            granted >= asked + keep,
            "handed over before the reservation lapsed"
        );
        assert!(granted < asked + 3 * keep, "the kept core stayed idle");
    }
}
