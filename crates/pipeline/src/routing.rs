//! The routing table: which stage receives which event, and over which
//! channel it travels when the stages are separate processes.
//!
//! Every driver routes by this one table: the in-process runner sends each
//! output to the inboxes of its receivers, the stage processes publish it on
//! its channel and hand a received message to their machine only when the
//! table names their stage. A new event gets one row in [`TABLE`] (a test
//! fails while any event schema has none).

use pushgrasp_events::{Event, Stage};

/// How an event travels between stage processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Channel {
    /// Handed to a process when it starts (its standard input).
    Start,
    /// The `model` topic, which keeps its last sample for late joiners.
    Model,
    /// A worker's request to the perturb stage (request-response).
    Work,
    /// The perturb stage's answer to one worker's request.
    Reply,
    /// The `results` topic, read by the aggregator.
    Results,
    /// The `control` topic: progress, stop and result, read by everyone who
    /// must react to them.
    Control,
    /// Made by the receiving stage's own driver (its clock, its view of who
    /// is alive); never sent between stages.
    Local,
}

/// Where an event goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Route {
    pub channel: Channel,
    /// The stages whose machines receive the event. An event addressed to
    /// one worker ([`addressee`]) reaches only that worker.
    pub receivers: &'static [Stage],
}

const STAGES_BUT_PLAN: &[Stage] = &[
    Stage::Contour,
    Stage::Perturb,
    Stage::Worker,
    Stage::Aggregate,
];

/// The table: for every event schema, its channel and its receivers.
pub const TABLE: &[(&str, Route)] = &[
    (
        "pushgrasp.RunInfo",
        Route::new(Channel::Start, STAGES_BUT_PLAN),
    ),
    (
        "pushgrasp.PlanRequest",
        Route::new(Channel::Start, &[Stage::Contour]),
    ),
    (
        "pushgrasp.ObjectModel",
        Route::new(
            Channel::Model,
            &[Stage::Perturb, Stage::Worker, Stage::Aggregate],
        ),
    ),
    (
        "pushgrasp.WorkRequest",
        Route::new(Channel::Work, &[Stage::Perturb]),
    ),
    (
        "pushgrasp.PerturbationBatch",
        Route::new(Channel::Reply, &[Stage::Worker]),
    ),
    (
        "pushgrasp.WorkIdle",
        Route::new(Channel::Reply, &[Stage::Worker]),
    ),
    (
        "pushgrasp.EvalResult",
        Route::new(Channel::Results, &[Stage::Aggregate]),
    ),
    (
        "pushgrasp.LeaseRequeued",
        Route::new(Channel::Results, &[Stage::Aggregate]),
    ),
    // Progress confirms folded leases to the perturb stage.
    (
        "pushgrasp.Progress",
        Route::new(Channel::Control, &[Stage::Perturb, Stage::Plan]),
    ),
    // Stop and result end the sampling and let idle workers go.
    (
        "pushgrasp.Stop",
        Route::new(
            Channel::Control,
            &[Stage::Perturb, Stage::Worker, Stage::Plan],
        ),
    ),
    (
        "pushgrasp.PlanResult",
        Route::new(
            Channel::Control,
            &[Stage::Perturb, Stage::Worker, Stage::Plan],
        ),
    ),
    // A policy's decision bounds and shapes the leases of its round.
    (
        "pushgrasp.Allocation",
        Route::new(Channel::Control, &[Stage::Perturb]),
    ),
    (
        "pushgrasp.Tick",
        Route::new(Channel::Local, &[Stage::Perturb]),
    ),
    (
        "pushgrasp.WorkerLost",
        Route::new(Channel::Local, &[Stage::Perturb]),
    ),
    // The plan's deadline ends the fold where it is.
    (
        "pushgrasp.Deadline",
        Route::new(Channel::Control, &[Stage::Aggregate]),
    ),
];

impl Route {
    const fn new(channel: Channel, receivers: &'static [Stage]) -> Route {
        Route { channel, receivers }
    }
}

/// The route of events of schema `schema`; `None` for a schema the table
/// does not know.
pub fn route_of(schema: &str) -> Option<Route> {
    TABLE
        .iter()
        .find_map(|(name, route)| (*name == schema).then_some(*route))
}

/// The route of `event`. An event the table misses (a test guards against
/// that) goes nowhere.
pub fn route(event: &Event) -> Route {
    route_of(event.schema()).unwrap_or(Route::new(Channel::Local, &[]))
}

/// The one worker an event is meant for, if it is addressed.
pub fn addressee(event: &Event) -> Option<u32> {
    match event {
        Event::PerturbationBatch(b) => Some(b.worker),
        Event::WorkIdle(i) => Some(i.worker),
        _ => None,
    }
}

/// Whether the machine of `stage` (instance `instance`) receives `event`.
pub fn delivers(event: &Event, stage: Stage, instance: u32) -> bool {
    route(event).receivers.contains(&stage)
        && (stage != Stage::Worker || addressee(event).is_none_or(|w| w == instance))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pushgrasp_events::{Tick, WorkIdle};

    #[test]
    fn every_event_schema_has_exactly_one_row() {
        for schema in pushgrasp_events::EVENT_SCHEMAS {
            let rows = TABLE.iter().filter(|(name, _)| name == schema).count();
            assert_eq!(rows, 1, "{schema} has {rows} rows in the routing table");
        }
        assert_eq!(TABLE.len(), pushgrasp_events::EVENT_SCHEMAS.len());
    }

    #[test]
    fn an_addressed_event_reaches_only_its_worker() {
        let idle = Event::WorkIdle(WorkIdle {
            worker: 2,
            done: true,
        });
        assert!(delivers(&idle, Stage::Worker, 2));
        assert!(!delivers(&idle, Stage::Worker, 1));
        assert!(!delivers(&idle, Stage::Perturb, 0));
    }

    #[test]
    fn driver_made_inputs_are_local_to_the_perturb_stage() {
        let tick = Event::Tick(Tick { now_ms: 5 });
        assert_eq!(route(&tick).channel, Channel::Local);
        assert!(delivers(&tick, Stage::Perturb, 0));
        assert!(!delivers(&tick, Stage::Aggregate, 0));
    }
}
