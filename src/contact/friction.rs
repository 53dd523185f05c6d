//! Coulomb friction by return mapping on a penalty-regularised stick law.

/// The tangential force of a contact after the return mapping.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrictionOutcome {
    /// Tangential force `tau` (N/m), along the contact tangent; the force on
    /// the slave is `-tau t`.
    pub tau: f64,
    /// Whether the contact sticks (elastic predictor accepted).
    pub stick: bool,
}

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sticks_below_the_cone_and_slides_on_it() {
        let s = return_map(0.0, 100.0, 0.01, 0.5, 10.0);
        assert_eq!(s, FrictionOutcome { tau: 1.0, stick: true });
        let s = return_map(4.0, 100.0, 0.02, 0.5, 10.0);
        assert_eq!(s, FrictionOutcome { tau: 5.0, stick: false });
        let s = return_map(0.0, 100.0, -1.0, 0.5, 10.0);
        assert_eq!(s, FrictionOutcome { tau: -5.0, stick: false });
        // Open contact: no friction.
        assert_eq!(return_map(3.0, 100.0, 0.0, 0.5, -1.0).tau, 0.0);
    }
}
