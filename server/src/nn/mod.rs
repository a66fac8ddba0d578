//! Network building blocks every learner shares: PyTorch's layer initialisation,
//! the optimisers, and state dicts to and from safetensors.

pub mod init;
pub mod optim;
pub mod random;
pub mod weights;
