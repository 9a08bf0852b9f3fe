//! Behaviour of the tape itself: recording, no_grad, detach, accumulation, freeing of
//! saved values, and that gradcheck catches a wrong backward.

mod common;

use std::rc::Rc;

use autograd::ndarray::{arr1, ArrayD};
use autograd::{gradcheck, GradcheckConfig, Graph};
use common::rand_arr;

#[test]
fn gradient_of_a_square_sum() {
    let g = Graph::<f64>::new();
    let x = g.param(arr1(&[1.0, -2.0, 3.0]).into_dyn());
    let grads = x.mul(&x).sum_all().backward();
    assert_eq!(grads.get(&x).unwrap().as_slice().unwrap(), &[2.0, -4.0, 6.0]);
}

#[test]
fn unused_leaf_has_no_gradient_and_constants_get_none() {
    let g = Graph::<f64>::new();
    let x = g.param(arr1(&[1.0, 2.0]).into_dyn());
    let unused = g.param(arr1(&[5.0]).into_dyn());
    let c = g.constant(arr1(&[3.0, 4.0]).into_dyn());
    let grads = x.mul(&c).sum_all().backward();
    assert_eq!(grads.get(&x).unwrap().as_slice().unwrap(), &[3.0, 4.0]);
    assert!(grads.get(&unused).is_none());
    assert!(grads.get(&c).is_none());
    assert_eq!(grads.get_or_zeros(&unused).as_slice().unwrap(), &[0.0]);
}

#[test]
fn no_grad_records_no_backward_and_restores_recording() {
    let g = Graph::<f64>::new();
    let x = g.param(rand_arr(1, &[3, 4]));
    let y = g.no_grad(|| x.exp().sum_all());
    assert!(!y.requires_grad());
    assert!(g.is_recording());
    let z = x.exp().sum_all();
    assert!(z.requires_grad());
    let inf = Graph::<f64>::inference();
    let w = inf.param(rand_arr(2, &[2]));
    assert!(!w.exp().requires_grad());
}

#[test]
fn detach_blocks_the_gradient() {
    let g = Graph::<f64>::new();
    let x = g.param(arr1(&[2.0]).into_dyn());
    // d/dx (x * detach(x)) = detach(x) = 2, not 2x = 4
    let grads = x.mul(&x.detach()).sum_all().backward();
    assert_eq!(grads.get(&x).unwrap()[[0]], 2.0);
}

#[test]
fn backward_frees_saved_values() {
    let g = Graph::<f64>::new();
    let x = g.param(rand_arr(3, &[64, 64]));
    let h = x.exp(); // exp's backward keeps its output
    let kept = h.shared();
    let loss = h.log().sum_all(); // log's backward keeps its input (= h)
    drop(h);
    // the value of h is held by our handle, by exp's saved output and by log's saved input
    assert_eq!(Rc::strong_count(&kept), 3);
    let _ = loss.backward();
    assert_eq!(Rc::strong_count(&kept), 1, "backward must drop the closures it ran");
}

#[test]
#[should_panic(expected = "consumed")]
fn second_backward_panics_clearly() {
    let g = Graph::<f64>::new();
    let x = g.param(arr1(&[1.0]).into_dyn());
    let y = x.exp().sum_all();
    let _ = y.backward();
    let _ = y.backward();
}

#[test]
#[should_panic(expected = "do not broadcast")]
fn shape_errors_name_the_op_and_shapes() {
    let g = Graph::<f64>::new();
    let a = g.constant(ArrayD::zeros(autograd::ndarray::IxDyn(&[2, 3])));
    let b = g.constant(ArrayD::zeros(autograd::ndarray::IxDyn(&[4])));
    let _ = a.add(&b);
}

#[test]
fn gradcheck_catches_a_wrong_backward() {
    // x^2 with a backward that forgets the factor 2
    let wrong = |g: &Graph<f64>, v: &[autograd::Var<f64>]| {
        let x = &v[0];
        let y = x.value().mapv(|a| a * a);
        let xs = x.shared();
        g.op("bad_square", y, &[x], move |grad, _| vec![Some(grad * &*xs)])
    };
    let report = gradcheck(wrong, &[rand_arr(4, &[3, 3])], &GradcheckConfig::default());
    assert!(!report.passed());
    let w = report.worst.expect("worst element");
    approx::assert_abs_diff_eq!(w.analytic * 2.0, w.numeric, epsilon = 1e-6);
    // and accepts the right one
    let right = |_: &Graph<f64>, v: &[autograd::Var<f64>]| v[0].mul(&v[0]);
    assert!(gradcheck(right, &[rand_arr(4, &[3, 3])], &GradcheckConfig::default()).passed());
}

#[test]
fn gradcheck_samples_a_subset_when_asked() {
    let cfg = GradcheckConfig { max_elements: Some(5), ..GradcheckConfig::default() };
    let report = gradcheck(|_, v| v[0].exp(), &[rand_arr(5, &[10, 10])], &cfg);
    assert!(report.passed());
    assert_eq!(report.checked, 5);
}
