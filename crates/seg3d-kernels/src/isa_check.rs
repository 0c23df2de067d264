//! Choosing an instruction set, with the errors that can refuse one: `SEG3D_CPU_ISA` naming no
//! set, or a set this CPU lacks. Apart from `isa.rs` so that the set itself does not depend on
//! the crate's errors, which name it.

use crate::error::{KernelError, Result};
use crate::isa::{ISA_ENV_VAR, Isa, Machine};

impl Isa {
    /// The set named by `SEG3D_CPU_ISA` (checked against this CPU), or [`Isa::detect`] when unset.
    pub fn from_env() -> Result<Isa> {
        match std::env::var(ISA_ENV_VAR) {
            Err(_) => Ok(Isa::detect()),
            Ok(value) => {
                let isa = Isa::parse(&value).ok_or(KernelError::UnknownIsa { value })?;
                isa.check()?;
                Ok(isa)
            }
        }
    }

    /// `Ok` if this CPU runs the set, else [`KernelError::IsaUnavailable`].
    pub fn check(self) -> Result<()> {
        Machine::new(self).map(|_| ()).ok_or(KernelError::IsaUnavailable { isa: self })
    }
}
