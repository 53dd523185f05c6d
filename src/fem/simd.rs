//! A hot kernel compiled for the widest vector instructions the CPU has,
//! chosen at run time: the crate is built for the baseline `x86-64`
//! (SSE2, two lanes), so that one binary runs everywhere. The grain
//! factor's row solve is the one kernel that gains from it (the boundary
//! compliance's sparse product, tried, did not: its rows come from L3).
//!
//! A kernel runs inside [`run`] as an `#[inline(always)]` closure whose
//! callees are `#[inline(always)]` too: the whole is then compiled again
//! for each width. A kernel that uses no fused multiply-add (Rust
//! contracts none) and reduces in a fixed order gives the same bits at
//! every width; its test checks each width against the portable path.

/// A vector width to compile a kernel for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Width {
    /// The build's own target (SSE2 on `x86-64`; any other architecture).
    Portable,
    /// AVX2 (four lanes of `f64`).
    Avx2,
    /// AVX-512F (eight lanes of `f64`).
    Avx512,
}

impl Width {
    /// The widest this CPU has.
    pub fn widest() -> Self {
        [Width::Avx512, Width::Avx2]
            .into_iter()
            .find(|w| w.available())
            .unwrap_or(Width::Portable)
    }

    /// Whether this CPU has it.
    pub fn available(self) -> bool {
        match self {
            Width::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Width::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Width::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// Runs `kernel` compiled for `width`, which the CPU must have (panics
/// otherwise: [`Width::available`]).
#[inline(always)]
pub fn run<R>(width: Width, kernel: impl FnOnce() -> R) -> R {
    assert!(width.available(), "this CPU has no {width:?}");
    match width {
        Width::Portable => kernel(),
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX2, asserted above.
        Width::Avx2 => unsafe { on_avx2(kernel) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512F, asserted above.
        Width::Avx512 => unsafe { on_avx512(kernel) },
        #[cfg(not(target_arch = "x86_64"))]
        _ => unreachable!("not available"),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn on_avx2<R>(kernel: impl FnOnce() -> R) -> R {
    kernel()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn on_avx512<R>(kernel: impl FnOnce() -> R) -> R {
    kernel()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_widest_width_is_available_and_portable_always_is() {
        assert!(Width::Portable.available());
        assert!(Width::widest().available());
        assert_eq!(run(Width::widest(), || 2 + 2), 4);
    }
}
