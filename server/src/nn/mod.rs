//! Network building blocks every learner shares: PyTorch's layer initialisation,
//! the optimisers, state dicts to and from safetensors, and why one cannot be loaded.

pub mod checkpoint_error;
pub mod flat;
pub mod init;
pub mod optim;
pub mod random;
pub mod weights;
