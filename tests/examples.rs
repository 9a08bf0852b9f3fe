//! The examples run as tests (each is a module of this file; their `main` is public for it), so that they keep working
//! and not merely building: `custom_loss_term` registers a term and trains with it,
//! `head_on_my_network` trains the head on a network of its own. (`infer_pair` reads its
//! command line, which the test harness owns; tests/pretrained.rs covers what it calls.)

#[path = "../examples/custom_loss_term.rs"]
mod custom_loss_term;
#[path = "../examples/head_on_my_network.rs"]
mod head_on_my_network;

/// A second term under the example's name, and one under a name no flag could spell.
struct Named(&'static str);

impl<T: scve::autograd::Float> scve::losses::Term<T> for Named {
    fn name(&self) -> &'static str {
        self.0
    }
    fn help(&self) -> &'static str {
        "a test's term"
    }
    fn needs_head(&self) -> bool {
        false
    }
    fn default_weight(&self) -> f64 {
        0.0
    }
    fn value(&self, x: &scve::losses::TermInputs<'_, T>) -> scve::autograd::Var<T> {
        x.out.last_disp().sum_all()
    }
}

static AGAIN: Named = Named("grad_match");
static BAD: Named = Named("Grad Match");

#[test]
fn custom_loss_term_checks_registers_and_trains_its_term() {
    custom_loss_term::main().unwrap();
    assert!(scve::losses::registry::names().contains(&"grad_match"));
    assert!(scve::losses::registry::find("grad_match").is_ok());
    // a name is registered once, and is a word a flag can spell
    let e = scve::losses::register(&AGAIN).unwrap_err();
    assert!(e.contains("grad_match") && e.contains("already registered"), "{e}");
    assert!(scve::losses::register(&BAD).unwrap_err().contains("lowercase"));
    assert!(scve::losses::register(&Named("regression")).is_err(), "the library's names are taken");
}

#[test]
fn head_on_my_network_trains() {
    head_on_my_network::main().unwrap();
}
