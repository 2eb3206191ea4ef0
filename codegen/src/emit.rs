//! The scheduled programs as Rust source: quote → `syn::File` → prettyplease, with a
//! `// @generated` header. Only core `f64` arithmetic and the `f64` methods `sqrt`, `exp`, `ln`,
//! `sin`, `cos`, `tanh`, `abs`, `copysign` appear (tanh and sech² are emitted through one `exp`); no allocation, no panics, no loops.

use crate::backstep::Law;
use crate::expr::Func;
use crate::model::Model;
use crate::schedule::{Op, Operand, Program};
use proc_macro2::{Ident, Literal, Span, TokenStream};
use quote::{format_ident, quote};

/// Names of the emitted bindings and parameters, chosen so they never collide with model symbols.
struct Names {
    symbols: Vec<String>,
    temp_prefix: String,
}

impl Names {
    fn new(symbols: &[String]) -> Names {
        let prefix = ["t", "tmp", "v_", "w_"]
            .into_iter()
            .find(|p| {
                !symbols
                    .iter()
                    .any(|s| s.strip_prefix(p).is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit())))
            })
            .unwrap_or("t__");
        Names { symbols: symbols.to_vec(), temp_prefix: prefix.to_string() }
    }

    fn temp(&self, prog: &Program, k: u32) -> Ident {
        match prog.names.get(&k) {
            Some(n) if !self.symbols.iter().any(|s| s == n) => Ident::new(n, Span::call_site()),
            _ => format_ident!("{}{}", self.temp_prefix, k as usize),
        }
    }

    fn sym(&self, k: u32) -> Ident {
        Ident::new(&self.symbols[k as usize], Span::call_site())
    }
}

fn lit(c: f64) -> TokenStream {
    let l = Literal::f64_unsuffixed(c.abs());
    if c < 0.0 { quote!((-#l)) } else { quote!(#l) }
}

fn operand(n: &Names, prog: &Program, o: &Operand) -> TokenStream {
    match *o {
        Operand::Temp(k) => {
            let i = n.temp(prog, k);
            quote!(#i)
        }
        Operand::Sym(k) => {
            let i = n.sym(k);
            quote!(#i)
        }
        Operand::Const(c) => lit(c),
    }
}

/// Where the emitted code takes sqrt, exp, |·| and copysign from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Math {
    /// `f64` methods (`z.sqrt()`): std.
    #[default]
    Std,
    /// `libm::sqrt(z)`, …: core only, for `#![no_std]` crates that depend on `libm`.
    Libm,
}

fn body(n: &Names, prog: &Program, math: Math) -> TokenStream {
    let lets = prog.instrs.iter().map(|ins| {
        let dst = n.temp(prog, ins.dst);
        let o = |x: &Operand| operand(n, prog, x);
        let rhs = match &ins.op {
            Op::Add(a, b) => {
                let (a, b) = (o(a), o(b));
                quote!(#a + #b)
            }
            Op::Sub(a, b) => {
                let (a, b) = (o(a), o(b));
                quote!(#a - #b)
            }
            Op::Mul(a, b) => {
                let (a, b) = (o(a), o(b));
                quote!(#a * #b)
            }
            Op::Div(a, b) => {
                let (a, b) = (o(a), o(b));
                quote!(#a / #b)
            }
            Op::Neg(a) => {
                let a = o(a);
                quote!(-#a)
            }
            Op::Call(f, a) => {
                let a = o(a);
                match (math, f.table().libm) {
                    (Math::Libm, Some(name)) => {
                        let m = format_ident!("{}", name);
                        quote!(libm::#m(#a))
                    }
                    _ => {
                        let m = format_ident!("{}", f.table().name);
                        quote!(#a.#m())
                    }
                }
            }
            Op::Abs(a) => {
                let a = o(a);
                match math {
                    Math::Std => quote!(#a.abs()),
                    Math::Libm => quote!(libm::fabs(#a)),
                }
            }
            Op::CopySign(a, b) => {
                // A literal sign source needs no parentheses inside the call.
                let b = match b {
                    Operand::Const(c) if *c < 0.0 => {
                        let l = Literal::f64_unsuffixed(c.abs());
                        quote!(-#l)
                    }
                    _ => o(b),
                };
                let a = o(a);
                match math {
                    Math::Std => quote!(#a.copysign(#b)),
                    Math::Libm => quote!(libm::copysign(#a, #b)),
                }
            }
            Op::NonNeg(a, strict) => {
                let a = o(a);
                if *strict { quote!(#a > 0.0) } else { quote!(#a >= 0.0) }
            }
            Op::And(a, b) => {
                let (a, b) = (o(a), o(b));
                quote!(#a && #b)
            }
        };
        quote!(let #dst = #rhs;)
    });
    quote!(#(#lets)*)
}

fn destructure(names: &[String], param: &Ident) -> TokenStream {
    let ids = names.iter().map(|s| Ident::new(s, Span::call_site()));
    quote!(let [#(#ids),*] = #param;)
}

fn decl_names(ds: &[crate::model::Decl]) -> Vec<String> {
    ds.iter().map(|d| d.name.clone()).collect()
}

/// The whole generated file for a model: constants naming the inputs, `LawValues`, `law` and
/// `plant`.
pub fn emit(
    model: &Model,
    source_label: &str,
    symbols: &[String],
    law: &Program,
    plant: &Program,
    law_derived: &Law,
    math: Math,
) -> String {
    let n = Names::new(symbols);
    let order = model.order();
    let states = decl_names(&model.states);
    let est = decl_names(&model.estimated);
    let known = decl_names(&model.known);
    let gains = decl_names(&model.gains);
    let refs: Vec<String> = (0..=order).map(|k| format!("r{k}")).collect();
    let (ns, ne, nk, ng, nr, na) = (order, est.len(), known.len(), gains.len(), order + 1, order - 1);
    let input_name = model.input.name.clone();
    let _ = law_derived;

    let p_x = format_ident!("in_x");
    let p_th = format_ident!("in_theta");
    let p_k = format_ident!("in_known");
    let p_g = format_ident!("in_rho");
    let p_r = format_ident!("in_r");
    let d_x = destructure(&states, &p_x);
    let d_th = destructure(&est, &p_th);
    let d_k = destructure(&known, &p_k);
    let d_g = destructure(&gains, &p_g);
    let d_r = destructure(&refs, &p_r);
    let input = Ident::new(&input_name, Span::call_site());

    let out = |name: &str, prog: &Program| -> TokenStream {
        prog.outputs
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, o)| operand(&n, prog, o))
            .unwrap_or_else(|| quote!(f64::NAN))
    };
    let alpha: Vec<TokenStream> = (1..=na).map(|i| out(&format!("alpha{i}"), law)).collect();
    let e: Vec<TokenStream> = (1..=ns).map(|i| out(&format!("e{i}"), law)).collect();
    let u = out("u", law);
    let d = out("d", law);
    let domain = match &law.domain {
        Some(o) => {
            let t = operand(&n, law, o);
            quote!(#t)
        }
        None => quote!(true),
    };
    let plant_domain = match &plant.domain {
        Some(o) => {
            let t = operand(&n, plant, o);
            quote!(#t)
        }
        None => quote!(true),
    };
    let law_body = body(&n, law, math);
    let plant_body = body(&n, plant, math);
    let f: Vec<TokenStream> = (1..=ns).map(|i| out(&format!("f{i}"), plant)).collect();
    let _ = plant_domain;

    let doc_law = format!(
        " The backstepping law of `{source_label}`: u, α1..α{na}, e1..e{ns} and D = ∂(eq. 27)/∂u.\n\n Inputs: state ({}), estimates ({}), known constants ({}), gains ({}), reference r0..r{order}.",
        states.join(", "),
        est.join(", "),
        known.join(", "),
        gains.join(", ")
    );
    let doc_plant = format!(" Right-hand side dx/dt = f(x, θ, {input_name}) of `{source_label}`.");
    let c_states = states.iter().map(|s| quote!(#s));
    let c_est = est.iter().map(|s| quote!(#s));
    let c_known = known.iter().map(|s| quote!(#s));
    let c_gains = gains.iter().map(|s| quote!(#s));

    let tokens = quote! {
        /// Names of the states, in chain order.
        pub const STATES: [&str; #ns] = [#(#c_states),*];
        /// Name of the input.
        pub const INPUT: &str = #input_name;
        /// Names of the estimated parameters θ, in input order.
        pub const ESTIMATED: [&str; #ne] = [#(#c_est),*];
        /// Names of the known constants, in input order.
        pub const KNOWN: [&str; #nk] = [#(#c_known),*];
        /// Names of the gains ρ, in input order.
        pub const GAINS: [&str; #ng] = [#(#c_gains),*];

        /// What [`law`] returns; raw values (no checks beyond `domain_ok`).
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub struct LawValues {
            /// The input that solves the last backstepping equation.
            pub u: f64,
            /// Virtual controls α1..α(n−1) (desired x2..xn).
            pub alpha: [f64; #na],
            /// Errors e1 = x1 − r0, e(i+1) = x(i+1) − αi.
            pub e: [f64; #ns],
            /// Coefficient of u in the last equation; u = −c0/D, singular as D → 0.
            pub d: f64,
            /// Every sqrt argument was ≥ 0 and every ln argument > 0.
            pub domain_ok: bool,
        }

        #[doc = #doc_law]
        #[inline]
        #[allow(non_snake_case, unused_variables, clippy::all)]
        pub fn law(#p_x: [f64; #ns], #p_th: [f64; #ne], #p_k: [f64; #nk], #p_g: [f64; #ng], #p_r: [f64; #nr]) -> LawValues {
            #d_x
            #d_th
            #d_k
            #d_g
            #d_r
            #law_body
            LawValues { u: #u, alpha: [#(#alpha),*], e: [#(#e),*], d: #d, domain_ok: #domain }
        }

        #[doc = #doc_plant]
        #[inline]
        #[allow(non_snake_case, unused_variables, clippy::all)]
        pub fn plant(#p_x: [f64; #ns], #p_th: [f64; #ne], #p_k: [f64; #nk], in_u: f64) -> [f64; #ns] {
            #d_x
            #d_th
            #d_k
            let #input = in_u;
            #plant_body
            [#(#f),*]
        }
    };
    let file: syn::File = match syn::parse2(tokens) {
        Ok(f) => f,
        // The tokens are built above from identifiers syn already accepted; failing here is a
        // generator bug, reported in the output so the build error points at it.
        Err(e) => return format!("compile_error!({:?});\n", format!("codegen produced unparsable code: {e}")),
    };
    let stats = law.stats();
    format!(
        "// @generated by codegen from {source_label}. Do not edit: edit the model file and rebuild.\n\
         // law: ops {}, divisions {}, sqrt {}, transcendental {}; critical path ≈ {} cycles\n\n{}",
        stats.ops,
        stats.divisions,
        stats.sqrt,
        stats.transcendental,
        stats.critical_path,
        prettyplease::unparse(&file)
    )
}

/// Function names usable in model files, for documentation and error messages.
pub fn model_functions() -> Vec<&'static str> {
    let mut v: Vec<&str> = Func::ALL.iter().filter(|f| **f != Func::Sech2).map(|f| f.table().name).collect();
    v.push("powi");
    v
}
