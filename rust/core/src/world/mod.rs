//! The ramp-merging world: the road, vehicles and their drivers, scenarios, and the simulator
//! that drives the ego through the safety filter.

pub mod driver;
pub mod road;
pub mod rollout;
pub mod scenario;
pub mod sim;
pub mod traffic;
pub mod vehicle;

pub use road::{Lane, Road};
pub use rollout::{Rollout, RolloutConfig};
pub use scenario::Scenario;
pub use sim::{Contact, Simulator, StepRecord};
pub use vehicle::Vehicle;
