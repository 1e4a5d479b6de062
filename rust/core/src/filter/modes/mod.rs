//! The filter's rules, one per mode: how α is chosen and what is applied. Each rule is a type in
//! its own file implementing [`Rule`], deciding from the [`Context`] the filter computed at the
//! state. The list below (`with_modes!`) registers them: the enum [`FilterMode`] (names,
//! `parse`, `ALL`) is generated from it here, the rule state [`RuleState`] and the one dispatch
//! in `rule_state.rs`. Two files, so that the configuration (`filter/config.rs`), which holds a
//! `FilterMode`, imports this file without importing the rules, which read the configuration.
//!
//! A new mode is its file, one line in the list, and its tests:
//!
//! ```ignore
//! // filter/modes/backup.rs
//! use super::{Adaptive, Context, Rule};
//! use crate::filter::FilterStep;
//!
//! #[derive(Debug, Clone, Default)]
//! pub struct Backup {
//!     committed: Option<usize>, // state: reset to the default by `SafetyFilter::reset`
//! }
//!
//! impl Rule for Backup {
//!     const WANTS_ROUTES: bool = true; // the simulator then fills `ctx.input.routes`
//!     fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
//!         let first = Adaptive.decide(ctx); // another rule, as the first stage
//!         // ... ctx.ego_route(), ctx.other_route(i), ctx.terms, ctx.lo, ctx.hi, ctx.cfg ...
//!         ctx.step(first.u, first.alpha, first.feasible)
//!     }
//! }
//!
//! // and in the list below:  Backup = "backup" => backup::Backup,
//! ```
//!
//! A field the rule reports goes into `Step` (filter/call.rs) and its
//! `Step::visit_decision`: from there it reaches every info dict, step record, rollout and
//! `FilterResult` in Python.

/// The list of modes, `Variant = "name" => module::Rule` each, handed to the macro `$then`:
/// `mode_enum` here (the rule modules and [`FilterMode`]) and `rule_state` in `rule_state.rs`
/// ([`RuleState`]) are generated from this one list.
macro_rules! with_modes {
    ($then:ident) => {
        $then! {
            /// ū clipped to the bounds: no safety; `feasible` (the set at ᾱ) is a diagnostic only.
            None = "none" => none::Clip,
            /// The traditional CBF: α = ᾱ.
            Fixed = "fixed" => fixed::Fixed,
            /// The paper's Algorithm 1 as printed: α for the next step from a forward-kinematics
            /// prediction, per-vehicle α_feasible (stateful).
            Paper = "paper" => paper::Paper,
            /// The exact smallest feasible α* over all vehicles together, α = max(ᾱ, α*) (default).
            #[default]
            Adaptive = "adaptive" => adaptive::Adaptive,
            /// The adaptive action, applied only if a backup maneuver stays valid after it over the
            /// look-ahead window, else the closest action that keeps one (stateful).
            Backup = "backup" => backup::Backup,
        }
    };
}

/// Generates, from the list: the rule modules and the enum `FilterMode` (a
/// [`crate::names::named_enum!`]).
macro_rules! mode_enum {
    ( $( $(#[$meta:meta])* $variant:ident = $name:literal => $module:ident :: $rule:ident ),+ $(,)? ) => {
        $( pub(crate) mod $module; pub use $module::$rule; )+

        crate::names::named_enum! {
            /// How the filter decides (which rule runs): one per file in `filter/modes/`.
            #[derive(Default)]
            pub enum FilterMode: "mode" {
                $( $(#[$meta])* $variant = $name ),+
            }
        }
    };
}

with_modes!(mode_enum);

mod context;
mod rule_state;

pub use context::{Context, Rule};
pub use rule_state::RuleState;
