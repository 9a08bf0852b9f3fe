//! The tape's profiler: op names, calls, and forward and backward time attributed where the
//! op computes; nothing collected unless started, nothing while paused.

use std::time::Duration;

use autograd::ndarray::{arr1, ArrayD};
use autograd::{profile, Graph};

/// An op whose forward computes for `fwd` and whose backward takes `bwd` (a stand-in for a
/// kernel: the profiler must charge the op, not its neighbours, for both).
fn slow(x: &autograd::Var<f64>, fwd: Duration, bwd: Duration) -> autograd::Var<f64> {
    std::thread::sleep(fwd);
    let y: ArrayD<f64> = x.value().clone();
    x.graph().op("slow", y, &[x], move |g, _| {
        std::thread::sleep(bwd);
        vec![Some(g)]
    })
}

#[test]
fn ops_are_charged_for_their_own_forward_and_backward() {
    profile::start();
    let g = Graph::<f64>::new();
    let x = g.param(arr1(&[1.0, 2.0, 3.0]).into_dyn());
    let y = x.mul(&x);
    let z = slow(&y, Duration::from_millis(30), Duration::from_millis(20));
    let loss = z.exp().sum_all();
    loss.backward();
    let p = profile::stop().expect("started");
    let t = |n: &str| p.ops.get(n).copied().unwrap_or_else(|| panic!("no {n} in {:?}", p.ops.keys()));
    assert_eq!((t("mul").calls, t("slow").calls, t("exp").calls, t("sum").calls), (1, 1, 1, 1));
    assert!(t("slow").forward >= Duration::from_millis(30) && t("slow").backward >= Duration::from_millis(20));
    // the neighbours are not charged for it
    for n in ["mul", "exp", "sum"] {
        assert!(
            t(n).forward < Duration::from_millis(20) && t(n).backward < Duration::from_millis(20),
            "{n}: {:?}",
            t(n)
        );
    }
    let table = p.table(Duration::from_millis(60), 1, "step");
    assert!(table.lines().nth(1).unwrap().starts_with("slow"), "largest first:\n{table}");
    assert!(table.contains("outside ops"));
}

#[test]
fn nothing_is_collected_unless_started_or_while_paused() {
    assert!(profile::stop().is_none());
    let g = Graph::<f64>::inference();
    let x = g.constant(arr1(&[1.0]).into_dyn());
    let _ = x.exp();
    assert!(profile::stop().is_none(), "not started: nothing");
    profile::start();
    profile::set_running(false);
    let _ = x.exp();
    profile::set_running(true);
    let _ = x.sqrt();
    let p = profile::stop().unwrap();
    assert!(!p.ops.contains_key("exp") && p.ops["sqrt"].calls == 1, "{:?}", p.ops);
}
