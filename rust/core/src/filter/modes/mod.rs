//! The filter's rules, one per mode: how α is chosen and what is applied. Each rule is a type in
//! its own file implementing [`Rule`], deciding from the [`Context`] the filter computed at the
//! state. The list at the bottom registers them: the enum [`FilterMode`] (names, `parse`, `ALL`),
//! the rule state [`RuleState`] and the one dispatch are generated from it, in that order.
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
//! A field the rule reports goes into `Step` (filter/safety.rs) and its
//! `Step::visit_decision`: from there it reaches every info dict, step record, rollout and
//! `FilterResult` in Python.

mod context;

pub use context::{Context, Rule};

use super::safety::FilterStep;

/// Generates, from `Variant = "name" => module::Rule` lines: the modules, the enum `FilterMode`
/// (a [`crate::names::named_enum!`]), and `RuleState`, a rule with its state per mode, whose
/// methods are the one dispatch (a match, so static).
macro_rules! modes {
    ( $( $(#[$meta:meta])* $variant:ident = $name:literal => $module:ident :: $rule:ident ),+ $(,)? ) => {
        $( mod $module; pub use $module::$rule; )+

        crate::names::named_enum! {
            /// How the filter decides (which rule runs): one per file in `filter/modes/`.
            #[derive(Default)]
            pub enum FilterMode: "mode" {
                $( $(#[$meta])* $variant = $name ),+
            }
        }

        /// The rule of a filter's mode, with its state (saved with the filter's state).
        #[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
        pub enum RuleState {
            $( $variant($rule) ),+
        }

        impl RuleState {
            /// The rule of `mode`, in its initial state.
            pub fn new(mode: FilterMode) -> Self {
                match mode {
                    $( FilterMode::$variant => RuleState::$variant(<$rule>::default()) ),+
                }
            }

            pub fn mode(&self) -> FilterMode {
                match self {
                    $( RuleState::$variant(_) => FilterMode::$variant ),+
                }
            }

            #[inline]
            pub fn decide(&mut self, ctx: &Context<'_>) -> FilterStep {
                match self {
                    $( RuleState::$variant(r) => r.decide(ctx) ),+
                }
            }

            pub fn reset(&mut self) {
                match self {
                    $( RuleState::$variant(r) => r.reset() ),+
                }
            }

            pub fn state_fits(&self, cfg: &crate::filter::FilterConfig) -> bool {
                match self {
                    $( RuleState::$variant(r) => r.state_fits(cfg) ),+
                }
            }

            #[inline]
            pub fn wants_routes(&self) -> bool {
                match self {
                    $( RuleState::$variant(_) => <$rule as Rule>::WANTS_ROUTES ),+
                }
            }
        }
    };
}

modes! {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_in_core_order_and_their_rules() {
        assert_eq!(
            FilterMode::NAMES[..4],
            ["none", "fixed", "paper", "adaptive"]
        );
        assert_eq!(FilterMode::default(), FilterMode::Adaptive);
        for &m in FilterMode::ALL {
            assert_eq!(FilterMode::parse(m.name()).unwrap(), m);
            assert_eq!(RuleState::new(m).mode(), m);
        }
        // These rules do not read routes: under them the simulator computes none.
        for m in [
            FilterMode::None,
            FilterMode::Fixed,
            FilterMode::Paper,
            FilterMode::Adaptive,
        ] {
            assert!(!RuleState::new(m).wants_routes());
        }
        assert!(RuleState::new(FilterMode::Backup).wants_routes());
    }
}
