//! Host↔device traffic of the model and its training step, counted.
//!
//! On a GPU every tensor read back to the host is a synchronising round trip (the queue drains
//! before the copy), so a training step should make a few of them whatever the model's size.
//! The synchronising reads of the training path go through [`read`] (several small tensors are
//! concatenated and read at once), which counts them on the calling thread; [`counts`] gives the
//! totals so far, on any device (the CPU makes the same calls).

use std::cell::Cell;

use burn::tensor::{Tensor, TensorData};

thread_local! {
    static READS: Cell<u64> = const { Cell::new(0) };
    static READ_VALUES: Cell<u64> = const { Cell::new(0) };
}

/// Transfers counted on this thread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct Transfers {
    /// Synchronising device → host reads.
    pub reads: u64,
    /// Values (tensor elements) those reads brought back.
    pub values_read: u64,
}

impl std::ops::Sub for Transfers {
    type Output = Transfers;
    fn sub(self, earlier: Transfers) -> Transfers {
        Transfers {
            reads: self.reads - earlier.reads,
            values_read: self.values_read - earlier.values_read,
        }
    }
}

/// The totals counted on this thread so far.
pub fn counts() -> Transfers {
    Transfers {
        reads: READS.with(Cell::get),
        values_read: READ_VALUES.with(Cell::get),
    }
}

/// A tensor's data on the host: one read.
pub fn read<const D: usize, K: burn::tensor::kind::Basic>(tensor: Tensor<D, K>) -> TensorData {
    READS.with(|c| c.set(c.get() + 1));
    READ_VALUES.with(|c| c.set(c.get() + tensor.shape().num_elements() as u64));
    tensor.into_data()
}
