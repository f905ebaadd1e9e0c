//! Parameter counting as PyTorch's `sum(p.numel() for p in model.parameters())`: every float
//! parameter, but not the BatchNorm running statistics that burn visits like parameters.

use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::Tensor;

/// How to read a parameter's size.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Count {
    /// From the declared shapes (lazily initialised parameters stay uninitialised).
    Shapes,
    /// From the materialised tensors (every parameter is initialised first).
    Materialised,
}

/// Number of parameters of `module`, without BatchNorm running statistics.
pub fn parameter_count<M: Module>(module: &M, how: Count) -> usize {
    struct Visitor {
        path: Vec<String>,
        how: Count,
        n: usize,
    }
    impl ModuleVisitor for Visitor {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let running = matches!(
                self.path.last().map(String::as_str),
                Some("running_mean" | "running_var")
            );
            if !running {
                self.n += match self.how {
                    Count::Shapes => param.lazy_shape().num_elements(),
                    Count::Materialised => param.val().shape().num_elements(),
                };
            }
        }
    }
    let mut v = Visitor {
        path: Vec::new(),
        how,
        n: 0,
    };
    module.visit(&mut v);
    v.n
}

/// The path (`backbone.layers.0.…`) of the first float tensor of `module` holding a NaN or an
/// infinity, BatchNorm running statistics included; `None` when every value is finite.
pub fn first_non_finite<M: Module>(module: &M) -> Option<String> {
    struct Visitor {
        path: Vec<String>,
        found: Option<String>,
    }
    impl ModuleVisitor for Visitor {
        fn enter_module(&mut self, name: &str, _container: &str) {
            self.path.push(name.to_string());
        }
        fn exit_module(&mut self, _name: &str, _container: &str) {
            self.path.pop();
        }
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            if self.found.is_none() && !param.val().is_finite().all().into_scalar::<bool>() {
                self.found = Some(self.path.join("."));
            }
        }
    }
    let mut v = Visitor {
        path: Vec::new(),
        found: None,
    };
    module.visit(&mut v);
    v.found
}
