//! One module per subcommand.

pub mod bench;
pub mod convergence;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod log;
pub mod plan;
pub mod replay;
pub mod request;
pub mod resume;
pub mod shapes;
pub mod stage;
pub mod station;
pub mod station_bench;
pub mod sweep;
