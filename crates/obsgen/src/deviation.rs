//! People who deviate from the task: the five kinds of deviation and their
//! per-step rates.
//!
//! Every step of a trajectory (every leaf the tree draws, in its order) draws
//! at most one deviation, independently of the others: with probability
//! [`Deviations::pause`] a pause, [`Deviations::repeat`] a repeat, and so on,
//! and with `1 -` [`Deviations::total`] none. The kinds, and what they leave
//! in the frames and the labels:
//!
//! | kind | frames | labels |
//! |---|---|---|
//! | `pause` | the step, then a pause: frames of the idle signature (every feature 1 with probability [`IDLE_PROBABILITY`]) | the step's; none on the pause |
//! | `repeat` | the step, then the same leaf again (its signature, a fresh duration) | the step's on both |
//! | `skip` | none: the step happens unseen (a missed detection), the task moves on as if it were done | none (the step has no frame) |
//! | `foreign` | the step, then an action the task does not know: uniform noise, every feature 1 with probability [`FOREIGN_PROBABILITY`] (categorical features: uniform over the symbols, [`crate::Features::foreign_row`]) | the step's; none on the foreign frames |
//! | `swap` | this step and the next one in the opposite order (even where the tree forbids it), each with its own frames | each step's own, as of the order done |
//!
//! A swap uses up the next step (neither draws another deviation); a swap
//! drawn at the last step is no deviation. Inserted actions (pause, repeat,
//! foreign) last a duration drawn like a leaf's ([`crate::ObsConfig::duration`]).
//! Labels follow the order the steps were done in, skipped steps included
//! (`htm::Task::behaviours_along`): "the first leg assembled" is the first
//! one done, seen or not.

use crate::ObsError;

/// The probability of each feature being 1 in a pause frame (the idle signature).
pub const IDLE_PROBABILITY: f64 = 0.05;

/// The probability of each feature being 1 in a frame of a foreign action (uniform noise).
pub const FOREIGN_PROBABILITY: f64 = 0.5;

/// Per-step probabilities of the five kinds of deviation (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Deviations {
    /// A pause after the step.
    pub pause: f64,
    /// The step done again.
    pub repeat: f64,
    /// The step unseen.
    pub skip: f64,
    /// A foreign action after the step.
    pub foreign: f64,
    /// This step and the next in the opposite order.
    pub swap: f64,
}

/// The kind of one deviation, or of the step a frame belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Kind {
    /// A pause (idle frames).
    Pause,
    /// A repeated step.
    Repeat,
    /// A step not seen.
    Skip,
    /// A foreign action (noise frames).
    Foreign,
    /// Two steps in the opposite order.
    Swap,
}

impl Kind {
    /// Every kind, in the order of [`Deviations`]' fields (the order a step's draw tries them).
    pub const ALL: [Kind; 5] = [Kind::Pause, Kind::Repeat, Kind::Skip, Kind::Foreign, Kind::Swap];

    /// Its name in configs, data files and reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Kind::Pause => "pause",
            Kind::Repeat => "repeat",
            Kind::Skip => "skip",
            Kind::Foreign => "foreign",
            Kind::Swap => "swap",
        }
    }

    /// The kind of a name.
    #[must_use]
    pub fn from_name(name: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.name() == name)
    }
}

impl Deviations {
    /// No deviation: the paper's people, who follow the task exactly.
    pub const NONE: Deviations = Deviations { pause: 0.0, repeat: 0.0, skip: 0.0, foreign: 0.0, swap: 0.0 };

    /// A total rate `r` per step, shared equally by the five kinds.
    #[must_use]
    pub fn uniform(r: f64) -> Self {
        let each = r / 5.0;
        Self { pause: each, repeat: each, skip: each, foreign: each, swap: each }
    }

    /// The rate of one kind.
    #[must_use]
    pub fn rate(&self, kind: Kind) -> f64 {
        match kind {
            Kind::Pause => self.pause,
            Kind::Repeat => self.repeat,
            Kind::Skip => self.skip,
            Kind::Foreign => self.foreign,
            Kind::Swap => self.swap,
        }
    }

    /// Sets the rate of one kind.
    pub fn set(&mut self, kind: Kind, rate: f64) {
        match kind {
            Kind::Pause => self.pause = rate,
            Kind::Repeat => self.repeat = rate,
            Kind::Skip => self.skip = rate,
            Kind::Foreign => self.foreign = rate,
            Kind::Swap => self.swap = rate,
        }
    }

    /// The probability that a step deviates at all.
    #[must_use]
    pub fn total(&self) -> f64 {
        Kind::ALL.iter().map(|&k| self.rate(k)).sum()
    }

    /// Whether every rate is 0.
    #[must_use]
    pub fn is_none(&self) -> bool {
        Kind::ALL.iter().all(|&k| self.rate(k) == 0.0)
    }

    /// Checks the rates.
    ///
    /// # Errors
    /// [`ObsError::BadDeviation`] for a rate that is not in [0, 1], or rates
    /// whose total exceeds 1.
    pub fn validate(&self) -> Result<(), ObsError> {
        for k in Kind::ALL {
            let r = self.rate(k);
            if !(0.0..=1.0).contains(&r) {
                return Err(ObsError::BadDeviation(format!("the {} rate {r} is not in [0, 1]", k.name())));
            }
        }
        let total = self.total();
        if total > 1.0 + 1e-12 {
            return Err(ObsError::BadDeviation(format!(
                "the rates add up to {total}, more than 1 (a step draws at most one deviation)"
            )));
        }
        Ok(())
    }

    /// The deviation drawn by a step from a uniform number `u` in [0, 1):
    /// the kinds in the order of [`Kind::ALL`], each over its rate.
    pub(crate) fn pick(&self, u: f64) -> Option<Kind> {
        let mut acc = 0.0;
        for k in Kind::ALL {
            acc += self.rate(k);
            if u < acc {
                return Some(k);
            }
        }
        None
    }
}

impl std::str::FromStr for Deviations {
    type Err = ObsError;

    /// `R`: a total rate per step shared equally by the five kinds
    /// ([`Deviations::uniform`]); or `kind=rate,...` (kinds not named are 0),
    /// e.g. `pause=0.02,skip=0.01`. Checked as [`Deviations::validate`] does.
    fn from_str(text: &str) -> Result<Self, ObsError> {
        let bad = |m: String| ObsError::BadDeviation(m);
        let text = text.trim();
        let d = if !text.contains('=') {
            let r: f64 = text.parse().map_err(|_| bad(format!("`{text}` is neither a rate nor `kind=rate,...`")))?;
            Deviations::uniform(r)
        } else {
            let mut d = Deviations::NONE;
            let mut seen = Vec::new();
            for part in text.split(',').map(str::trim).filter(|p| !p.is_empty()) {
                let (name, rate) = part.split_once('=').ok_or_else(|| bad(format!("`{part}` is not `kind=rate`")))?;
                let kind = Kind::from_name(name.trim()).ok_or_else(|| {
                    bad(format!("`{}` is not a kind of deviation (pause, repeat, skip, foreign, swap)", name.trim()))
                })?;
                if seen.contains(&kind) {
                    return Err(bad(format!("`{}` is given twice", kind.name())));
                }
                seen.push(kind);
                let r: f64 = rate
                    .trim()
                    .parse()
                    .map_err(|_| bad(format!("`{}`: `{}` is not a number", kind.name(), rate.trim())))?;
                d.set(kind, r);
            }
            d
        };
        d.validate()?;
        Ok(d)
    }
}

/// What a frame shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum FrameKind {
    /// The start row.
    Start,
    /// A step of the task, in the tree's order.
    Step,
    /// A step done out of order (one of a swapped pair).
    Swapped,
    /// A step done again.
    Repeat,
    /// A pause.
    Pause,
    /// A foreign action.
    Foreign,
}

impl FrameKind {
    /// Its name in data files and reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            FrameKind::Start => "start",
            FrameKind::Step => "step",
            FrameKind::Swapped => "swap",
            FrameKind::Repeat => "repeat",
            FrameKind::Pause => "pause",
            FrameKind::Foreign => "foreign",
        }
    }

    /// Whether the frame is off the task tree (a deviation).
    #[must_use]
    pub fn is_deviation(self) -> bool {
        !matches!(self, FrameKind::Start | FrameKind::Step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_draws_each_kind_over_its_rate() {
        let d = Deviations { pause: 0.1, repeat: 0.2, skip: 0.0, foreign: 0.3, swap: 0.1 };
        assert_eq!(d.pick(0.0), Some(Kind::Pause));
        assert_eq!(d.pick(0.099), Some(Kind::Pause));
        assert_eq!(d.pick(0.1), Some(Kind::Repeat));
        assert_eq!(d.pick(0.29), Some(Kind::Repeat));
        assert_eq!(d.pick(0.31), Some(Kind::Foreign));
        assert_eq!(d.pick(0.65), Some(Kind::Swap));
        assert_eq!(d.pick(0.75), None);
        assert_eq!(Deviations::NONE.pick(0.0), None);
        assert!((d.total() - 0.7).abs() < 1e-15);
    }

    #[test]
    fn rates_are_checked() {
        assert!(Deviations::uniform(1.0).validate().is_ok());
        assert!(Deviations::uniform(1.01).validate().is_err());
        assert!(Deviations { pause: -0.1, ..Deviations::NONE }.validate().is_err());
        assert!(Deviations { skip: f64::NAN, ..Deviations::NONE }.validate().is_err());
        assert_eq!(Kind::from_name("swap"), Some(Kind::Swap));
        assert_eq!(Kind::from_name("wander"), None);
    }

    #[test]
    fn rates_are_read_from_text() {
        assert_eq!("0.1".parse::<Deviations>().unwrap(), Deviations::uniform(0.1));
        let d: Deviations = " pause=0.02, skip = 0.01 ".parse().unwrap();
        assert_eq!(d, Deviations { pause: 0.02, skip: 0.01, ..Deviations::NONE });
        for (text, says) in [
            ("wander=0.1", "not a kind"),
            ("pause=0.1,pause=0.2", "twice"),
            ("pause", "neither"),
            ("pause=x", "not a number"),
            ("pause=0.6,skip=0.6", "add up to"),
            ("-0.1", "not in [0, 1]"),
        ] {
            let e = text.parse::<Deviations>().unwrap_err().to_string();
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
