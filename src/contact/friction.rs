//! Coulomb friction by return mapping on a penalty-regularised stick law,
//! and the consistency check of a frozen stick/slip state.
//!
//! Within one Newton solve the stick/slip state of each contact is frozen
//! (a sticking contact takes its elastic trial force, a sliding one
//! `mu lambda` in a fixed direction), which keeps the Newton problem smooth;
//! after it converges, [`consistent`] checks every contact against the
//! Coulomb law and the solve repeats with the corrected states until none
//! changes. Freezing is what lets a near-frictionless grain at rest settle:
//! per-iterate return mapping would flip the sliding direction with every
//! round-off change of the tiny slip.

/// The tangential force of a contact.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionOutcome {
    /// Tangential force `tau` (N/m), along the contact tangent; the force on
    /// the slave is `-tau t`.
    pub tau: f64,
    /// Whether the contact sticks (elastic predictor accepted).
    pub stick: bool,
}

/// Relative tolerance of the Coulomb law in the consistency check.
pub const COULOMB_TOLERANCE: f64 = 1e-6;

/// Return mapping: trial `tau_n + eps_t ds`; stick if `|trial| <= mu lambda`,
/// else slip at `mu lambda` in the trial's direction.
pub fn return_map(tau_n: f64, eps_t: f64, ds: f64, mu: f64, lambda: f64) -> FrictionOutcome {
    let trial = tau_n + eps_t * ds;
    let limit = mu * lambda.max(0.0);
    if trial.abs() <= limit {
        FrictionOutcome { tau: trial, stick: true }
    } else {
        FrictionOutcome { tau: limit * trial.signum(), stick: false }
    }
}

/// The force under a frozen state: sticking takes the trial, sliding takes
/// `mu lambda` in the frozen direction `sign`.
pub fn frozen(stick: bool, sign: f64, trial: f64, mu: f64, lambda: f64) -> FrictionOutcome {
    if stick {
        FrictionOutcome { tau: trial, stick: true }
    } else {
        FrictionOutcome { tau: mu * lambda.max(0.0) * sign, stick: false }
    }
}

/// Whether a frozen state agrees with the Coulomb law for the trial force
/// `trial`: a sticking contact must lie inside the cone, a sliding one must
/// have its trial beyond the cone on its own side. `None` when consistent,
/// else the corrected state `(stick, sign)`.
pub fn consistent(stick: bool, sign: f64, trial: f64, mu: f64, lambda: f64) -> Option<(bool, f64)> {
    let limit = mu * lambda.max(0.0);
    let slack = COULOMB_TOLERANCE * limit + 1e-300;
    if stick {
        (trial.abs() > limit + slack).then_some((false, trial.signum()))
    } else if sign * trial < limit - slack {
        // The slide stopped or reversed: it passes through the cone first.
        Some((true, sign))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sticks_below_the_cone_and_slides_on_it() {
        assert_eq!(return_map(0.0, 100.0, 0.01, 0.5, 10.0), FrictionOutcome { tau: 1.0, stick: true });
        assert_eq!(return_map(4.0, 100.0, 0.02, 0.5, 10.0), FrictionOutcome { tau: 5.0, stick: false });
        assert_eq!(return_map(0.0, 100.0, -1.0, 0.5, 10.0), FrictionOutcome { tau: -5.0, stick: false });
        // Open contact: no friction.
        assert_eq!(return_map(3.0, 100.0, 0.0, 0.5, -1.0).tau, 0.0);
    }

    #[test]
    fn frozen_states_and_their_consistency() {
        assert_eq!(frozen(false, -1.0, 3.0, 0.5, 10.0).tau, -5.0);
        assert_eq!(frozen(true, 1.0, 3.0, 0.5, 10.0).tau, 3.0);
        assert_eq!(consistent(true, 1.0, 4.0, 0.5, 10.0), None);
        assert_eq!(consistent(true, 1.0, -6.0, 0.5, 10.0), Some((false, -1.0)));
        assert_eq!(consistent(false, 1.0, 6.0, 0.5, 10.0), None);
        assert_eq!(consistent(false, 1.0, 4.0, 0.5, 10.0), Some((true, 1.0)));
        assert_eq!(consistent(false, 1.0, -9.0, 0.5, 10.0), Some((true, 1.0)));
    }
}
