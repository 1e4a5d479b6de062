//! The keywords of `gymnasium.make("SafeMerge-v0", ...)` (all but `scenario` and `render_mode`),
//! parsed into the core's configurations. The Python envs pass them through unchanged; an error
//! names the keyword (`filter="adaptve"` is an invalid value for `filter`).

use serde::Deserialize;

use super::config::{ActionMode, EnvConfig, RewardConfig};
use crate::error::Result;
use crate::filter::{ChanceMode, FilterConfig, FilterMode, FilterOverrides, SafeSet};

/// The keywords that set the filter: the mode, then settings of the scenario's `filter` table.
pub const FILTER_KEYWORDS: [&str; 8] = [
    "filter",
    "alpha",
    "eta",
    "r_safe",
    "chance",
    "others_acc_bounds",
    "safe_set",
    "safe_radii",
];
/// The keywords that set the env ([`EnvConfig`]).
pub const ENV_KEYWORDS: [&str; 4] = ["action", "alpha_range", "k_nearest", "reward"];

/// The keywords, typed; an absent (or None) keyword keeps its default.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keywords {
    /// The filter mode; absent: "adaptive", whatever the scenario's `filter.mode` says.
    pub filter: Option<String>,
    /// ᾱ, η, R_safe and the chance form; absent: the scenario's.
    pub alpha: Option<f64>,
    pub eta: Option<f64>,
    pub r_safe: Option<f64>,
    pub chance: Option<String>,
    /// Mode `backup`: the envelope of the other vehicles' accelerations it assumes; absent: the
    /// scenario's.
    pub others_acc_bounds: Option<[f64; 2]>,
    /// The safe set's shape and the ellipse's semi-axes [r_lon, r_lat]; absent: the scenario's.
    pub safe_set: Option<String>,
    pub safe_radii: Option<[f64; 2]>,
    /// The action layout; absent: "accel".
    pub action: Option<String>,
    /// The range of ᾱ under `action="accel_alpha"`; absent: [0, 1].
    pub alpha_range: Option<[f64; 2]>,
    /// How many nearest other vehicles the observation holds; absent: 4.
    pub k_nearest: Option<usize>,
    /// Reward weights by name; absent ones keep their defaults.
    pub reward: Option<RewardConfig>,
}

impl Keywords {
    /// The filter overrides (to layer over a scenario's filter) and the env configuration these
    /// keywords ask for. Each keyword is checked on its own here (the filter settings against
    /// the defaults of the others); an error names the keyword.
    pub fn configs(&self) -> Result<(FilterOverrides, EnvConfig)> {
        let mode = match &self.filter {
            Some(s) => FilterMode::parse_as("filter", s)?,
            None => FilterMode::default(),
        };
        if let Some(c) = &self.chance {
            ChanceMode::parse_as("chance", c)?;
        }
        if let Some(c) = &self.safe_set {
            SafeSet::parse_as("safe_set", c)?;
        }
        let overrides = FilterOverrides {
            mode: Some(mode.name().to_string()),
            alpha: self.alpha,
            eta: self.eta,
            r_safe: self.r_safe,
            chance: self.chance.clone(),
            others_acc_bounds: self.others_acc_bounds,
            safe_set: self.safe_set.clone(),
            safe_radii: self.safe_radii,
            ..FilterOverrides::default()
        };
        overrides.apply(FilterConfig::default())?;
        let defaults = EnvConfig::default();
        let env = EnvConfig {
            action: match &self.action {
                Some(s) => ActionMode::parse_as("action", s)?,
                None => defaults.action,
            },
            alpha_range: self.alpha_range.unwrap_or(defaults.alpha_range),
            k_nearest: self.k_nearest.unwrap_or(defaults.k_nearest),
            reward: self.reward.unwrap_or(defaults.reward),
            time_limit: defaults.time_limit,
        };
        env.validate()?;
        Ok((overrides, env))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err(k: Keywords) -> String {
        k.configs().unwrap_err().to_string()
    }

    #[test]
    fn defaults_are_adaptive_and_the_default_env() {
        let (f, e) = Keywords::default().configs().unwrap();
        assert_eq!(f.mode.as_deref(), Some("adaptive"));
        assert_eq!(
            f,
            FilterOverrides {
                mode: f.mode.clone(),
                ..Default::default()
            }
        );
        assert_eq!(e, EnvConfig::default());
    }

    #[test]
    fn keywords_set_their_fields() {
        let k = Keywords {
            filter: Some("fixed".into()),
            alpha: Some(2.0),
            chance: Some("paper".into()),
            action: Some("accel_alpha".into()),
            alpha_range: Some([0.5, 3.0]),
            k_nearest: Some(2),
            ..Default::default()
        };
        let (f, e) = k.configs().unwrap();
        let c = f.apply(FilterConfig::default()).unwrap();
        assert_eq!(
            (c.mode, c.alpha, c.chance),
            (FilterMode::Fixed, 2.0, ChanceMode::Paper)
        );
        assert_eq!(
            (e.action, e.alpha_range, e.k_nearest),
            (ActionMode::AccelAlpha, [0.5, 3.0], 2)
        );
    }

    #[test]
    fn errors_name_the_keyword() {
        let e = err(Keywords {
            filter: Some("adaptve".into()),
            ..Default::default()
        });
        assert!(
            e.starts_with("invalid value for `filter`: \"adaptve\""),
            "{e}"
        );
        for (k, name) in [
            (
                Keywords {
                    eta: Some(1.0),
                    ..Default::default()
                },
                "eta",
            ),
            (
                Keywords {
                    r_safe: Some(-1.0),
                    ..Default::default()
                },
                "r_safe",
            ),
            (
                Keywords {
                    alpha: Some(f64::NAN),
                    ..Default::default()
                },
                "alpha",
            ),
            (
                Keywords {
                    chance: Some("approx".into()),
                    ..Default::default()
                },
                "chance",
            ),
            (
                Keywords {
                    others_acc_bounds: Some([1.0, 2.0]),
                    ..Default::default()
                },
                "others_acc_bounds",
            ),
            (
                Keywords {
                    others_acc_bounds: Some([f64::NAN, 0.0]),
                    ..Default::default()
                },
                "others_acc_bounds",
            ),
            (
                Keywords {
                    safe_set: Some("square".into()),
                    ..Default::default()
                },
                "safe_set",
            ),
            (
                Keywords {
                    safe_radii: Some([8.0, 0.0]),
                    ..Default::default()
                },
                "safe_radii",
            ),
            (
                Keywords {
                    filter: Some("backup".into()),
                    safe_set: Some("ellipse".into()),
                    ..Default::default()
                },
                "safe_set",
            ),
            (
                Keywords {
                    action: Some("steer".into()),
                    ..Default::default()
                },
                "action",
            ),
            (
                Keywords {
                    alpha_range: Some([1.0, 0.0]),
                    ..Default::default()
                },
                "alpha_range",
            ),
            (
                Keywords {
                    k_nearest: Some(0),
                    ..Default::default()
                },
                "k_nearest",
            ),
        ] {
            let e = err(k);
            assert!(e.starts_with(&format!("invalid value for `{name}`")), "{e}");
        }
    }

    #[test]
    fn the_keyword_lists_are_the_fields() {
        let fields: Vec<String> = serde_json_like_fields();
        let listed: Vec<&str> = FILTER_KEYWORDS
            .iter()
            .chain(&ENV_KEYWORDS)
            .copied()
            .collect();
        assert_eq!(fields, listed);
    }

    /// The field names of [`Keywords`], in order, from serde's own list (via an unknown field).
    fn serde_json_like_fields() -> Vec<String> {
        let e = toml::from_str::<Keywords>("zzz = 1")
            .unwrap_err()
            .to_string();
        let list = &e[e.find("expected one of").unwrap()..];
        list.split('`')
            .skip(1)
            .step_by(2)
            .map(str::to_string)
            .collect()
    }
}
