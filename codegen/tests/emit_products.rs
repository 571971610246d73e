//! Kernels of the shipped `hdv` derived to order 3 (products of
//! coordinates, see `docs/higher-order.md`): the emitted code for the
//! smallest planar case (snapshot), what the specialization does with the
//! real product terms, the refusal of run-time beam properties, and that
//! the linear part of an order-3 kernel is the order-1 kernel.
//! Review snapshot changes with `cargo insta review`; never bless blindly.
//! (The numbers of these kernels are checked against the generic path in
//! `tests/tests/order3_kernels.rs`.)

use kanegen::Config;
use kanegen::ir::DerivedSystem;
use kanegen::scene::{SceneSpec, SignalClass};
use kanegen::specialize::{DroppedKind, specialize};
use std::sync::OnceLock;

const BEAM: [(&str, f64); 5] = [
    ("L", 10.0),
    ("rho", 1.2),
    ("EA", 2.8e7),
    ("EIzz", 1.4e4),
    ("EIyy", 1.4e4),
];

/// `hdv` to order 3 (derived once: the order-3 derivation takes a while).
fn hdv3() -> &'static DerivedSystem {
    static SYS: OnceLock<DerivedSystem> = OnceLock::new();
    SYS.get_or_init(|| {
        kanegen::derive_model_order("hdv", 3)
            .expect("hdv derives to order 3")
            .system
    })
}

fn lateral() -> SceneSpec {
    SceneSpec::at_rest("lateral_translation").signal("v2", SignalClass::TimeVarying)
}

fn named(sys: &DerivedSystem, mu: [usize; 3]) -> Vec<(String, usize)> {
    sys.fields.iter().map(|f| f.name.clone()).zip(mu).collect()
}

fn kept(s: &kanegen::specialize::Specialized) -> Vec<&str> {
    s.system.fields.iter().map(|f| f.name.as_str()).collect()
}

/// One bending mode under lateral translation (state dimension 2): the
/// mass matrix depends on `q` (an `MQ2` table: `int rho (int_0^x u2'^2)^2`
/// times `q^2`), the residual has the cubic stiffness and the `qd^2 q`
/// inertia, the tip's axial displacement has its quartic term as a table,
/// and the `@generated` header names the order.
#[test]
fn hdv3_lateral_0_1_0() {
    let g = Config::new()
        .system(hdv3().clone())
        .modes3(0, 1, 0)
        .scene(lateral())
        .constants(&BEAM)
        .header_version(false)
        .generate()
        .expect("generate");
    let code = &g.files[0].1;
    assert!(
        code.contains("(order 3, term table"),
        "header names the order"
    );
    assert!(code.contains("fn jacobian_at_inplace"));
    assert!(code.contains("fn is_affine(&self) -> bool {\n        false"));
    assert!(code.contains("const MQ2_"), "q-dependent mass matrix");
    assert!(
        code.contains("const OUT_0_1: &'static [([usize; 4], f64)]"),
        "quartic output"
    );
    assert_eq!(g.kernels[0].order, 3);
    assert!(g.kernels[0].product_entries > 0);
    insta::assert_snapshot!(code);
}

/// Specialization of the real product terms, under lateral translation
/// with modes (2, 2, 2). What is asserted is read off the order-3 table
/// (`kanegen audit hdv --order 3`): the `s` equations have the
/// foreshortening inertia `int rho s_i int_0^x[u2'_j u2'_k]` times
/// `ddu2 u2` and `du2 du2`, and no term of `u3`'s equations survives
/// `w = 0, v3 = 0` (every one multiplies a rate of the base or `u3` itself).
#[test]
fn specialization_of_products() {
    let sys = hdv3();
    // Order 1: the stretch `s` is never excited by a lateral translation.
    let lin = kanegen::derive_model("hdv").expect("hdv").system;
    let s = specialize(&lin, &lateral(), &named(&lin, [2, 2, 2])).expect("specialize");
    assert_eq!(kept(&s), ["u2"]);
    // Order 3: `du2 du2` (and `ddu2 u2`) in the `s` equations excite `s`.
    let s = specialize(sys, &lateral(), &named(sys, [2, 2, 2])).expect("specialize");
    assert_eq!(kept(&s), ["s", "u2"]);
    assert!(
        s.system.equations[0]
            .terms
            .iter()
            .any(|t| t.products.len() == 1 && t.factors().all(|c| c.field == "u2")),
        "a u2 u2 product is kept in the s equations"
    );
    // Every kept term's factors are kept fields; u3's products went with u3
    // (which nothing excites), and the reason says so.
    for eq in &s.system.equations {
        for t in &eq.terms {
            assert!(t.factors().all(|c| c.field != "u3"), "{t:?}");
        }
    }
    assert!(s.dropped.iter().any(|d| d.kind == DroppedKind::Field
        && d.what.starts_with("field u3 ")
        && d.why.starts_with("nothing excites it")));
    assert!(s.dropped.iter().any(|d| d.kind == DroppedKind::Term
        && d.what.contains("* u2 * u3 * u3")
        && d.why == "field u3 is never excited"));
    // Products of a zero-mode field's coordinates go with that field: with
    // no modes for `s`, u2's `dds u2` term is dropped with that reason.
    let s = specialize(sys, &lateral(), &named(sys, [0, 2, 0])).expect("specialize");
    assert_eq!(kept(&s), ["u2"]);
    let d = s
        .dropped
        .iter()
        .find(|d| d.what.contains("* dds/dt^2 * u2"))
        .expect("the dds u2 product is dropped");
    assert_eq!(d.why, "field s has no modes");
    // Products whose motion factor vanishes (w3 = 0) are dropped for it.
    assert!(s.dropped.iter().any(|d| d.what.contains("(-2 w3)")
        && d.what.contains("* du2/dt * u2")
        && d.why.contains("w3 is zero")));
    // And the quartic tip term of u3 (zero modes) is an identically zero output term.
    assert!(s.dropped.iter().any(|d| d.kind == DroppedKind::OutputTerm
        && d.what.contains("* u3 * u3 * u3 * u3")
        && d.why.contains("field u3 has no modes")));
}

/// With run-time beam properties a kernel of products is refused, with the
/// reason and what to use instead.
#[test]
fn products_need_baked_constants() {
    let e = Config::new()
        .system(hdv3().clone())
        .modes3(0, 1, 0)
        .scene(lateral())
        .runtime_constants()
        .generate()
        .expect_err("refused");
    let text = kanegen::config::report(&e);
    assert!(text.contains("(order 3)"), "{text}");
    assert!(text.contains("need baked beam properties"), "{text}");
    assert!(text.contains("use the generic path"), "{text}");
}

/// The linear part of an order-3 kernel is the order-1 kernel: for a scene
/// where both keep the same fields (spin-up, `s` and `u2` forced at order
/// 1 already), every baked linear matrix is the same text. The order-1
/// kernel is the one the linear model has always produced; the order-3
/// derivation leaves the order-1 equations unchanged (docs/higher-order.md).
#[test]
fn linear_part_is_the_order_one_kernel() {
    let spin = SceneSpec::at_rest("spin_up").signal("w3", SignalClass::TimeVarying);
    let generate = |order: u8| {
        let g = Config::new()
            .model("hdv")
            .order(order)
            .modes3(2, 2, 0)
            .scene(spin.clone())
            .constants(&BEAM)
            .header_version(false)
            .generate()
            .expect("generate");
        assert_eq!(g.kernels[0].order, order);
        g.files[0].1.clone()
    };
    let (one, three) = (generate(1), generate(3));
    assert!(three.contains("const R3_") && !one.contains("const R3_"));
    // The item `const NAME: TYPE = VALUE;`, doc comment excluded.
    let item = |code: &str, name: &str| -> String {
        let start = code
            .find(&format!("const {name}:"))
            .unwrap_or_else(|| panic!("{name} in\n{code}"));
        let end = start + code[start..].find(";\n").expect("end of item");
        code[start..end].to_string()
    };
    let linear: Vec<String> = one
        .lines()
        .filter_map(|l| {
            let l = l.trim_start();
            let rest = l.strip_prefix("const ").or(l.strip_prefix("pub const "))?;
            let name = rest.split(':').next()?;
            ["MASS", "K_", "G_", "F_", "A_", "B_"]
                .iter()
                .any(|p| name.starts_with(p))
                .then(|| name.to_string())
        })
        .collect();
    assert!(linear.len() >= 5, "{linear:?}");
    for name in &linear {
        assert_eq!(item(&one, name), item(&three, name), "{name}");
    }
}
