//! Polyak averaging of target networks: `target ← (1-τ)·target + τ·online`.

use tch::nn::VarStore;

/// Errors when the two stores do not hold the same variables.
#[derive(Debug, thiserror::Error)]
#[error("target network has no variable `{0}` of the online network's shape")]
pub struct MissingVariable(pub String);

/// Updates every variable of `target` toward the online variable **of the same
/// name**. Matching by name, not by position, keeps the update right however the
/// stores happen to order their variables.
pub fn polyak_update(target: &VarStore, online: &VarStore, tau: f64) -> Result<(), MissingVariable> {
    let online = online.variables();
    let mut target = target.variables();
    tch::no_grad(|| {
        for (name, src) in &online {
            let dst = target.get_mut(name).filter(|t| t.size() == src.size()).ok_or_else(|| MissingVariable(name.clone()))?;
            let _ = dst.lerp_(src, tau);
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn::Init, Device};

    #[test]
    fn updates_by_name_not_by_order() {
        let online = VarStore::new(Device::Cpu);
        // Created in the opposite order in the two stores.
        let _ = online.root().var("a", &[1], Init::Const(10.0));
        let _ = online.root().var("b", &[1], Init::Const(100.0));
        let target = VarStore::new(Device::Cpu);
        let _ = target.root().var("b", &[1], Init::Const(0.0));
        let _ = target.root().var("a", &[1], Init::Const(0.0));

        polyak_update(&target, &online, 0.1).unwrap();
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
        let err = polyak_update(&target, &online, 0.5).unwrap_err();
        assert_eq!(err.to_string(), "target network has no variable `w` of the online network's shape");
    }
}
