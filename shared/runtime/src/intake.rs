//! A service's intake of one topic: drain the subscriber, validate each message, count and log
//! (at a bounded rate) the refused ones, keep the newest (ARCHITECTURE §13: a bad message is
//! dropped, counted, logged and changes nothing).
//!
//! [`Tally`] is the policy-free bookkeeping, apart from the transport (its tests feed it a
//! `Vec`); [`Intake`] puts it on a [`Subscriber`]. What a message *means* (which plan to adopt,
//! whether a state is stale) stays with the service's logic type: it is the `check`/`take`
//! closure an intake calls.

use std::fmt::Display;
use std::time::Duration;

use tracing::{info, warn};
use unstuck_msgs::{CommandMsg, StateMsg, TrajectoryMsg};

use crate::ipc::{IpcError, Message, Subscriber};
use crate::ratelimit::{InputWatch, RateLimited};

/// A message stamped with the tick it belongs to: of several, the newest is the one to answer.
pub trait Ticked {
    /// The message's tick.
    fn tick(&self) -> u64;
}

macro_rules! ticked {
    ($($msg:ty),*) => {
        $(impl Ticked for $msg {
            fn tick(&self) -> u64 {
                self.tick
            }
        })*
    };
}

ticked!(StateMsg, TrajectoryMsg, CommandMsg);

/// The counts of one input: messages refused (dropped, nothing changed) and valid ones skipped
/// for a newer one; each refusal logged as `"<what> dropped: <why>"`, at most one line a second
/// with the number held back.
#[derive(Debug, Clone)]
pub struct Tally {
    what: &'static str,
    refused: u64,
    skipped: u64,
    log: RateLimited,
}

impl Tally {
    /// The tally of an input named `what` in its log lines ("state", "mode event", …).
    pub fn new(what: &'static str) -> Self {
        Tally {
            what,
            refused: 0,
            skipped: 0,
            log: RateLimited::default(),
        }
    }

    /// Counts a refused message and logs why (rate-limited).
    pub fn refuse(&mut self, why: impl Display) {
        self.refused += 1;
        if let Some(held) = self.log.allow() {
            warn!(
                dropped = self.refused,
                suppressed = held,
                "{} dropped: {why}",
                self.what
            );
        }
    }

    /// Messages refused so far.
    pub fn refused(&self) -> u64 {
        self.refused
    }

    /// Valid messages skipped for a newer one so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// Counts a valid message that is not answered because a newer one is.
    pub fn skip(&mut self) {
        self.skipped += 1;
    }

    /// Hands every message `next` yields to `take`, in order; one `take` refuses is counted and
    /// logged. Returns how many messages there were.
    pub fn drain<T, E: Display, X>(
        &mut self,
        next: impl FnMut() -> Result<Option<T>, X>,
        mut take: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<usize, X> {
        self.try_drain(next, |m| Ok(take(m)))
    }

    /// The first message `next` yields that `take` accepts, as `take` returns it; the ones
    /// refused before it are counted and logged. `None` when the messages run out: a loop that
    /// publishes per message (`while let Some(x) = intake.next(…)? { publish(x)? }`) keeps its
    /// transport errors its own.
    pub fn next<T, R, E: Display, X>(
        &mut self,
        mut next: impl FnMut() -> Result<Option<T>, X>,
        mut take: impl FnMut(&T) -> Result<R, E>,
    ) -> Result<Option<R>, X> {
        while let Some(m) = next()? {
            match take(&m) {
                Ok(r) => return Ok(Some(r)),
                Err(e) => self.refuse(e),
            }
        }
        Ok(None)
    }

    /// [`Tally::drain`] for a `take` that can also fail outright (a sink, a publisher): its
    /// `Err` ends the drain and is returned; `Ok(Err(why))` is a refusal. Returns how many
    /// messages there were.
    pub fn try_drain<T, E: Display, X>(
        &mut self,
        mut next: impl FnMut() -> Result<Option<T>, X>,
        mut take: impl FnMut(&T) -> Result<Result<(), E>, X>,
    ) -> Result<usize, X> {
        let mut n = 0;
        while let Some(m) = next()? {
            n += 1;
            if let Err(e) = take(&m)? {
                self.refuse(e);
            }
        }
        Ok(n)
    }

    /// Of the messages `next` yields, the newest by tick that `check` accepts. An accepted one
    /// that a newer accepted one replaces counts as skipped; one no newer than the one kept
    /// (a duplicate, a late straggler) is passed over.
    pub fn newest<T: Ticked + Copy, E: Display, X>(
        &mut self,
        next: impl FnMut() -> Result<Option<T>, X>,
        mut check: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<Option<T>, X> {
        let mut newest: Option<T> = None;
        let mut skipped = 0;
        self.drain(next, |m: &T| {
            check(m)?;
            match &newest {
                Some(n) if n.tick() >= m.tick() => {}
                Some(_) => {
                    skipped += 1;
                    newest = Some(*m);
                }
                None => newest = Some(*m),
            }
            Ok::<(), E>(())
        })?;
        self.skipped += skipped;
        Ok(newest)
    }
}

/// One topic's subscriber with its [`Tally`].
#[derive(Debug)]
pub struct Intake<T: Message> {
    subscriber: Subscriber<T>,
    tally: Tally,
    watch: InputWatch,
}

impl<T: Message> Intake<T> {
    /// An intake on `subscriber`; its log lines name the message `T::NOUN`.
    pub fn new(subscriber: Subscriber<T>) -> Self {
        Intake {
            subscriber,
            tally: Tally::new(T::NOUN),
            watch: InputWatch::new(),
        }
    }

    /// Blocks until a message waits, `timeout` passes or a signal arrives
    /// ([`Subscriber::wait`]).
    pub fn wait(&self, timeout: Duration) -> Result<bool, IpcError> {
        self.subscriber.wait(timeout)
    }

    /// [`Intake::wait`] for the input a loop waits on: while nothing comes, logs "waiting for
    /// <noun> on <topic>" at once and then every [`crate::WAITING_LOG`], so that a user starting
    /// processes one by one sees what each one waits for.
    pub fn wait_logged(&mut self, timeout: Duration) -> Result<bool, IpcError> {
        let got = self.subscriber.wait(timeout)?;
        if !got && self.watch.idle() {
            let topic = T::TOPIC.name();
            info!(topic, "waiting for {} on {topic}", T::NOUN);
        }
        Ok(got)
    }

    /// A message is answered: whether it is the first of a streak since the last "waiting"
    /// line (log "… arrived" then).
    pub fn arrived(&mut self) -> bool {
        self.watch.arrived()
    }

    /// Every waiting message to `take`, in order ([`Tally::drain`]).
    pub fn drain<E: Display>(
        &mut self,
        take: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<usize, IpcError> {
        let sub = &self.subscriber;
        self.tally.drain(|| sub.receive(), take)
    }

    /// The first waiting message that `take` accepts, as `take` returns it ([`Tally::next`]).
    pub fn next<R, E: Display>(
        &mut self,
        take: impl FnMut(&T) -> Result<R, E>,
    ) -> Result<Option<R>, IpcError> {
        let sub = &self.subscriber;
        self.tally.next(|| sub.receive(), take)
    }

    /// Every waiting message to a `take` that can also fail outright ([`Tally::try_drain`]);
    /// its error type takes the transport's too.
    pub fn try_drain<E: Display, F: From<IpcError>>(
        &mut self,
        take: impl FnMut(&T) -> Result<Result<(), E>, F>,
    ) -> Result<usize, F> {
        let sub = &self.subscriber;
        self.tally
            .try_drain(|| sub.receive().map_err(F::from), take)
    }

    /// The newest waiting message that `check` accepts ([`Tally::newest`]).
    pub fn newest<E: Display>(
        &mut self,
        check: impl FnMut(&T) -> Result<(), E>,
    ) -> Result<Option<T>, IpcError>
    where
        T: Ticked,
    {
        let sub = &self.subscriber;
        self.tally.newest(|| sub.receive(), check)
    }

    /// The counts.
    pub fn tally(&mut self) -> &mut Tally {
        &mut self.tally
    }

    /// Messages refused so far.
    pub fn refused(&self) -> u64 {
        self.tally.refused
    }

    /// Valid messages skipped for a newer one so far.
    pub fn skipped(&self) -> u64 {
        self.tally.skipped
    }

    /// The subscriber.
    pub fn subscriber(&self) -> &Subscriber<T> {
        &self.subscriber
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Clone, Copy, PartialEq)]
    struct M {
        tick: u64,
        ok: bool,
    }

    impl Ticked for M {
        fn tick(&self) -> u64 {
            self.tick
        }
    }

    fn m(tick: u64, ok: bool) -> M {
        M { tick, ok }
    }

    /// A subscriber stand-in: yields `msgs` in order.
    fn source(msgs: Vec<M>) -> impl FnMut() -> Result<Option<M>, ()> {
        let mut it = msgs.into_iter();
        move || Ok(it.next())
    }

    fn check(x: &M) -> Result<(), String> {
        if x.ok {
            Ok(())
        } else {
            Err(format!("tick {} is bad", x.tick))
        }
    }

    #[test]
    fn drain_takes_every_message_in_order_and_counts_the_refused() {
        let mut t = Tally::new("state");
        let mut taken = Vec::new();
        let n = t
            .drain(source(vec![m(1, true), m(2, false), m(3, true)]), |x| {
                check(x)?;
                taken.push(x.tick);
                Ok::<(), String>(())
            })
            .unwrap();
        assert_eq!(n, 3);
        assert_eq!(taken, [1, 3]);
        assert_eq!((t.refused(), t.skipped()), (1, 0));
    }

    #[test]
    fn newest_keeps_the_newest_valid_and_counts_the_older_valid_as_skipped() {
        let mut t = Tally::new("trajectory");
        // 5 is refused although newest; 4 replaces 2 (skipped); the straggler 3 and the
        // duplicate 4 are passed over, not skipped.
        let msgs = vec![m(2, true), m(4, true), m(5, false), m(3, true), m(4, true)];
        let kept = t.newest(source(msgs), check).unwrap();
        assert_eq!(kept, Some(m(4, true)));
        assert_eq!((t.refused(), t.skipped()), (1, 1));
    }

    #[test]
    fn newest_of_nothing_or_only_refused_is_none() {
        let mut t = Tally::new("state");
        assert_eq!(t.newest(source(vec![]), check).unwrap(), None);
        assert_eq!(t.newest(source(vec![m(1, false)]), check).unwrap(), None);
        assert_eq!((t.refused(), t.skipped()), (1, 0));
    }

    #[test]
    fn next_returns_the_first_accepted_and_counts_the_refused_before_it() {
        let mut t = Tally::new("state");
        let mut src = source(vec![m(1, false), m(2, true), m(3, false), m(4, true)]);
        let take = |x: &M| check(x).map(|()| x.tick * 10);
        assert_eq!(t.next(&mut src, take).unwrap(), Some(20));
        assert_eq!(t.refused(), 1);
        assert_eq!(t.next(&mut src, take).unwrap(), Some(40));
        assert_eq!(t.next(&mut src, take).unwrap(), None);
        assert_eq!((t.refused(), t.skipped()), (2, 0));
    }

    #[test]
    fn try_drain_counts_refusals_and_ends_at_the_first_failure() {
        let mut t = Tally::new("state");
        let mut taken = Vec::new();
        let msgs = vec![m(1, true), m(2, false), m(3, true), m(4, true), m(5, true)];
        let r = t.try_drain(source(msgs), |x| {
            if x.tick == 4 {
                return Err(());
            }
            taken.push(x.tick);
            Ok(check(x))
        });
        assert_eq!(r, Err(()));
        assert_eq!(taken, [1, 2, 3], "nothing after the failure");
        assert_eq!(t.refused(), 1);
    }

    #[test]
    fn a_transport_error_ends_the_drain_with_that_error() {
        let mut t = Tally::new("state");
        let mut calls = 0;
        let r = t.drain(
            || {
                calls += 1;
                if calls == 1 {
                    Ok(Some(m(1, true)))
                } else {
                    Err("gone")
                }
            },
            check,
        );
        assert_eq!(r, Err("gone"));
        assert_eq!(t.refused(), 0);
    }
}
