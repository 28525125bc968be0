//! One module per subcommand.

pub mod bench;
pub mod convergence;
pub mod eval;
pub mod plan;
pub mod shapes;
pub mod sweep;
