//! Across the kernels: a NaN propagates as in the reference (and no further), and inputs the
//! kernels do not support are clear errors.

mod common;

use candle_core::{DType, Tensor};
use common::{dev, randn, reference, values};
use potr3d_core::rng::Rng;
use potr3d_kernels::attention::{attention_with_fault, AttnFault};

#[test]
fn nan_propagates_like_the_reference() {
    // A NaN in one query must not be hidden (e.g. by a clamp inside exp): it poisons its own
    // outputs in the fused kernels as in the reference, and nothing else.
    let mut rng = Rng::new(9);
    let (s, h, dh) = (27, 8, 8);
    let mut qv = values(&randn(&mut rng, &[2, s, h * dh], 0.0, 1.0));
    qv[3 * h * dh + 5] = f32::NAN; // item 0, query 3, head 0
    let q = Tensor::from_vec(qv, (2, s, h * dh), &dev()).unwrap();
    let k = randn(&mut rng, &[2, s, h * dh], 0.0, 1.0);
    let v = randn(&mut rng, &[2, s, h * dh], 0.0, 1.0);
    let nan_at = |t: &Tensor| values(t).iter().enumerate().filter(|(_, x)| x.is_nan()).map(|(i, _)| i).collect::<Vec<_>>();
    let reference = nan_at(&reference::attention_packed(&q, &k, &v, None, h).unwrap());
    assert!(!reference.is_empty());
    for portable in [false, true] {
        let y = attention_with_fault(&q, &k, &v, None, Some(h), AttnFault::None, portable).unwrap();
        assert_eq!(nan_at(&y), reference, "portable: {portable}");
    }
    let x = Tensor::new(&[[1f32, f32::NAN, 0.5, 2.0]], &dev()).unwrap();
    assert!(values(&potr3d_kernels::gelu_erf(&x).unwrap())[1].is_nan());
    let g = Tensor::ones(4, DType::F32, &dev()).unwrap();
    assert!(values(&potr3d_kernels::layer_norm(&x, &g, &g, 1e-5).unwrap()).iter().all(|v| v.is_nan()));
}

#[test]
fn unsupported_inputs_are_clear_errors() {
    let x = Tensor::zeros((4, 64), DType::F64, &dev()).unwrap();
    let g = Tensor::ones(64, DType::F64, &dev()).unwrap();
    let e = potr3d_kernels::layer_norm(&x, &g, &g, 1e-5).unwrap_err().to_string();
    assert!(e.contains("only f32"), "{e}");
    let e = potr3d_kernels::gelu_erf(&x).unwrap_err().to_string();
    assert!(e.contains("only f32"), "{e}");
    let e = potr3d_kernels::attention_packed(&x, &x, &x, None, 8).unwrap_err().to_string();
    assert!(e.contains("only f32"), "{e}");
    let q = Tensor::zeros((2, 5, 12), DType::F32, &dev()).unwrap();
    let e = potr3d_kernels::attention_packed(&q, &q, &q, None, 4).unwrap_err().to_string();
    assert!(e.contains("head dim 3"), "{e}");
    let g32 = Tensor::ones(32, DType::F32, &dev()).unwrap();
    let x32 = Tensor::zeros((4, 64), DType::F32, &dev()).unwrap();
    assert!(potr3d_kernels::layer_norm(&x32, &g32, &g32, 1e-5).is_err());
}
