//! Polyak averaging of target networks: `target ← (1-τ)·target + τ·online`.

use crate::nn::flat::FlatParams;

/// Errors when the two buffers do not hold the same variables.
#[derive(Debug, thiserror::Error)]
#[error("the target network's variables differ from the online network's (names or shapes)")]
pub struct LayoutMismatch;

/// Updates every variable of `target` toward the online variable **of the same
/// name**: both buffers are packed by name (`nn::flat`), so one `lerp_` over the
/// buffers is the per-variable update, however the stores order their variables.
pub fn polyak_update(target: &FlatParams, online: &FlatParams, tau: f64) -> Result<(), LayoutMismatch> {
    if !target.same_layout(online) {
        return Err(LayoutMismatch);
    }
    tch::no_grad(|| {
        let _ = target.data().shallow_clone().lerp_(online.data(), tau);
    });
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn::Init, nn::VarStore, Device};

    #[test]
    fn updates_by_name_not_by_order() {
        let online = VarStore::new(Device::Cpu);
        // Created in the opposite order in the two stores.
        let _ = online.root().var("a", &[1], Init::Const(10.0));
        let _ = online.root().var("b", &[1], Init::Const(100.0));
        let target = VarStore::new(Device::Cpu);
        let _ = target.root().var("b", &[1], Init::Const(0.0));
        let _ = target.root().var("a", &[1], Init::Const(0.0));

        polyak_update(&FlatParams::pack(target.variables()), &FlatParams::pack(online.variables()), 0.1).unwrap();
        let t = target.variables();
        assert!((f64::try_from(&t["a"]).unwrap() - 1.0).abs() < 1e-6);
        assert!((f64::try_from(&t["b"]).unwrap() - 10.0).abs() < 1e-5);
    }

    #[test]
    fn refuses_a_missing_variable() {
        let online = VarStore::new(Device::Cpu);
        let _ = online.root().var("w", &[2], Init::Const(1.0));
        let target = VarStore::new(Device::Cpu);
        let _ = target.root().var("v", &[2], Init::Const(1.0));
        let err = polyak_update(&FlatParams::pack(target.variables()), &FlatParams::pack(online.variables()), 0.5).unwrap_err();
        assert_eq!(err.to_string(), "the target network's variables differ from the online network's (names or shapes)");
    }
}
