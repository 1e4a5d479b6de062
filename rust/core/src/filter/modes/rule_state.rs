//! The rule of a filter's mode with its state: [`RuleState`], generated from the list of modes
//! (`with_modes!` in `mod.rs`), whose methods are the one dispatch (a match, so static).

use super::{Context, FilterMode, Rule};
use crate::filter::call::FilterStep;
use crate::filter::config::FilterConfig;

/// Generates, from the list: `RuleState`, a rule with its state per mode, and its methods.
macro_rules! rule_state {
    ( $( $(#[$meta:meta])* $variant:ident = $name:literal => $module:ident :: $rule:ident ),+ $(,)? ) => {
        /// The rule of a filter's mode, with its state (saved with the filter's state).
        #[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
        pub enum RuleState {
            $( $variant(super::$module::$rule) ),+
        }

        impl RuleState {
            /// The rule of `mode`, in its initial state.
            pub fn new(mode: FilterMode) -> Self {
                match mode {
                    $( FilterMode::$variant => RuleState::$variant(<super::$module::$rule>::default()) ),+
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

            pub fn state_fits(&self, cfg: &FilterConfig) -> bool {
                match self {
                    $( RuleState::$variant(r) => r.state_fits(cfg) ),+
                }
            }

            #[inline]
            pub fn wants_routes(&self) -> bool {
                match self {
                    $( RuleState::$variant(_) => <super::$module::$rule as Rule>::WANTS_ROUTES ),+
                }
            }
        }
    };
}

with_modes!(rule_state);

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
