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
pub const COULOMB_TOLERANCE: f64 = 1e-3;

/// A contact's frozen state within one Newton solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FrictionState {
    /// Sticking: the elastic trial force.
    Stick,
    /// Sliding at `mu lambda` with this sign.
    Slip(f64),
    /// Flipped between stick and slip too often within one step: it sits on
    /// the cone's edge, where stick and slip agree; its force is held at
    /// `mu lambda` in its trial's direction, with the sliding tangent, for the
    /// rest of the step (a smooth law, unlike a clamp at the kink).
    Locked(f64),
}

/// Return mapping: trial `tau_n + eps_t ds`; stick if `|trial| <= mu lambda`,
/// else slip at `mu lambda` in the trial's direction.
pub fn return_map(tau_n: f64, eps_t: f64, ds: f64, mu: f64, lambda: f64) -> FrictionOutcome {
    let trial = tau_n + eps_t * ds;
    let limit = mu * lambda.max(0.0);
    if trial.abs() <= limit {
        FrictionOutcome {
            tau: trial,
            stick: true,
        }
    } else {
        FrictionOutcome {
            tau: limit * trial.signum(),
            stick: false,
        }
    }
}

/// How far beyond the cone a frozen sticking contact's force may go before
/// it is held there: `STICK_CAP mu lambda` (1.5: all 20 five-grain runs of
/// the high-friction check complete; 2 and 3 left a run cycling).
pub const STICK_CAP: f64 = 1.5;

/// The force under a frozen state.
///
/// A frozen sticking contact takes its trial force, held within
/// `cap mu lambda`: a contact that unloads within a solve must not keep the
/// tangential force of the last step up to the moment it opens and then
/// drop it (a jump that stalls Newton at high friction); held, its force
/// goes to zero with `lambda`. The consistency check corrects the state
/// afterwards as before, so a converged solve is within the cone. `cap` is
/// `STICK_CAP`, or infinite for no hold (at low friction, where the jump is
/// negligible and a held stick force lets a nearly free grain drift).
pub fn frozen(state: FrictionState, trial: f64, mu: f64, lambda: f64, cap: f64) -> FrictionOutcome {
    let limit = mu * lambda.max(0.0);
    match state {
        FrictionState::Stick if trial.abs() > cap * limit => FrictionOutcome {
            tau: cap * limit * trial.signum(),
            stick: false,
        },
        FrictionState::Stick => FrictionOutcome {
            tau: trial,
            stick: true,
        },
        FrictionState::Slip(sign) => FrictionOutcome {
            tau: limit * sign,
            stick: false,
        },
        FrictionState::Locked(sign) => FrictionOutcome {
            tau: limit * sign,
            stick: false,
        },
    }
}

/// Whether a frozen state agrees with the Coulomb law for the trial force
/// `trial`, to `max(COULOMB_TOLERANCE mu lambda, precision)` (N/m;
/// `precision` is what the Newton tolerance resolves of the trial force): a
/// sticking contact must lie inside the cone, a sliding one must have its
/// trial beyond the cone on its own side. `None` when consistent, else the
/// corrected state.
pub fn consistent(state: FrictionState, trial: f64, mu: f64, lambda: f64, precision: f64) -> Option<FrictionState> {
    let limit = mu * lambda.max(0.0);
    let slack = (COULOMB_TOLERANCE * limit).max(precision);
    match state {
        FrictionState::Stick => (trial.abs() > limit + slack).then_some(FrictionState::Slip(trial.signum())),
        // The slide stopped or reversed: it passes through the cone first.
        FrictionState::Slip(sign) => (sign * trial < limit - slack).then_some(FrictionState::Stick),
        FrictionState::Locked(_) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sticks_below_the_cone_and_slides_on_it() {
        assert_eq!(
            return_map(0.0, 100.0, 0.01, 0.5, 10.0),
            FrictionOutcome { tau: 1.0, stick: true }
        );
        assert_eq!(
            return_map(4.0, 100.0, 0.02, 0.5, 10.0),
            FrictionOutcome { tau: 5.0, stick: false }
        );
        assert_eq!(
            return_map(0.0, 100.0, -1.0, 0.5, 10.0),
            FrictionOutcome {
                tau: -5.0,
                stick: false
            }
        );
        // Open contact: no friction.
        assert_eq!(return_map(3.0, 100.0, 0.0, 0.5, -1.0).tau, 0.0);
    }

    #[test]
    fn frozen_states_and_their_consistency() {
        use FrictionState::*;
        let inf = f64::INFINITY;
        assert_eq!(frozen(Slip(-1.0), 3.0, 0.5, 10.0, inf).tau, -5.0);
        assert_eq!(frozen(Stick, 3.0, 0.5, 10.0, inf).tau, 3.0);
        assert_eq!(frozen(Stick, 9.0, 0.5, 10.0, inf).tau, 9.0);
        assert_eq!(
            frozen(Locked(1.0), -7.0, 0.5, 10.0, inf),
            FrictionOutcome { tau: 5.0, stick: false }
        );
        // A held stick force: within STICK_CAP mu lambda, and zero with lambda.
        assert_eq!(frozen(Stick, 7.0, 0.5, 10.0, STICK_CAP).tau, 7.0);
        assert_eq!(
            frozen(Stick, -9.0, 0.5, 10.0, STICK_CAP),
            FrictionOutcome {
                tau: -7.5,
                stick: false
            }
        );
        assert_eq!(frozen(Stick, 9.0, 0.5, 0.0, STICK_CAP).tau, 0.0);
        assert_eq!(consistent(Stick, 4.0, 0.5, 10.0, 0.0), None);
        assert_eq!(consistent(Stick, -6.0, 0.5, 10.0, 0.0), Some(Slip(-1.0)));
        assert_eq!(consistent(Slip(1.0), 6.0, 0.5, 10.0, 0.0), None);
        assert_eq!(consistent(Slip(1.0), 4.0, 0.5, 10.0, 0.0), Some(Stick));
        assert_eq!(consistent(Slip(1.0), -9.0, 0.5, 10.0, 0.0), Some(Stick));
        // Within the tolerance both are accepted.
        assert_eq!(consistent(Stick, 5.004, 0.5, 10.0, 0.0), None);
        assert_eq!(consistent(Slip(1.0), 4.996, 0.5, 10.0, 0.0), None);
        assert_eq!(consistent(Stick, 5.5, 0.5, 10.0, 1.0), None);
    }
}
