//! The scheduled programs as Rust source: quote → `syn::File` → prettyplease, with a
//! `// @generated` header; the straight-line function bodies are printed directly as text in
//! prettyplease's style ([`body_text`]) and put in place of marker statements. Only core `f64` arithmetic and the `f64` methods `sqrt`, `exp`, `ln`,
//! `sin`, `cos`, `tanh`, `abs`, `copysign` appear (tanh and sech² are emitted through one `exp`); no allocation, no panics, no loops.

use crate::expr::Func;
use crate::model::{Decl, Model};
use crate::regression::{Regression, Source};
use crate::schedule::{Op, Operand, Program};
use proc_macro2::{Ident, Literal, Span, TokenStream};
use quote::{format_ident, quote};
use std::fmt::Write;

/// Names of the emitted bindings and parameters, chosen so they never collide with model symbols.
struct Names<'a> {
    /// The arena's symbols, borrowed (not copied) for the one emission.
    symbols: &'a [String],
    /// The symbols as a set: every named temp of every body is checked against them.
    symbol_set: rustc_hash::FxHashSet<&'a str>,
    temp_prefix: String,
}

/// `k` in decimal, as `write!` prints it, without the formatting machinery (every temp).
fn push_u32(out: &mut String, mut k: u32) {
    let mut buf = [0u8; 10];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (k % 10) as u8;
        k /= 10;
        if k == 0 {
            break;
        }
    }
    // One `push` a digit: cheaper than `extend` or `push_str` for so few bytes.
    for &b in &buf[i..] {
        out.push(char::from(b));
    }
}

/// `Literal::string(s)` as text, without building the literal: printable ASCII without quotes
/// or backslashes as it is (names and labels are usually that), else escaped as proc-macro2
/// escapes it (`escape_debug`, but `'` as is and `\0` as `\x00` before an octal digit).
fn str_lit(s: &str) -> String {
    let mut o = String::with_capacity(s.len() + 2);
    o.push('"');
    if s.bytes().all(|b| (0x20..0x7f).contains(&b) && b != b'"' && b != b'\\') {
        o.push_str(s);
    } else {
        let mut chars = s.chars();
        while let Some(ch) = chars.next() {
            if ch == '\0' {
                let octal = chars.as_str().starts_with(|c: char| ('0'..='7').contains(&c));
                o.push_str(if octal { r"\x00" } else { r"\0" });
            } else if ch == '\'' || ((' '..='~').contains(&ch) && ch != '"' && ch != '\\') || is_own_escape(ch) {
                // Its own escape (what `escape_debug` would find, slowly): printable ASCII and
                // the characters of `is_own_escape`.
                o.push(ch);
            } else {
                o.extend(ch.escape_debug());
            }
        }
    }
    o.push('"');
    o
}

/// Whether `ch` is its own `escape_debug` in the blocks that model docs use most (Latin-1,
/// Greek, phonetic extensions such as ᵢ, punctuation, super- and subscripts, arrows and
/// mathematical operators), their unassigned, space, control and format characters left out:
/// these are pushed as they are, not looked up in the printable tables. A unit test checks
/// every character of these ranges against `escape_debug`.
fn is_own_escape(ch: char) -> bool {
    matches!(
        ch as u32,
        0xA1..=0xAC
            | 0xAE..=0xFF
            | 0x370..=0x377
            | 0x384..=0x38A
            | 0x38C
            | 0x38E..=0x3A1
            | 0x3A3..=0x3FF
            | 0x1D00..=0x1DBF
            | 0x2010..=0x2027
            | 0x2030..=0x205E
            | 0x2070..=0x2071
            | 0x2074..=0x208E
            | 0x2090..=0x209C
            | 0x2190..=0x22FF
    )
}

/// `Literal::f64_unsuffixed(c).to_string()` without building the literal (`c` finite): as
/// proc-macro2 prints it, `Display` with `.0` appended when that has no point.
fn push_f64(out: &mut String, c: f64) {
    assert!(c.is_finite());
    let start = out.len();
    let _ = write!(out, "{c}");
    if !out[start..].contains('.') {
        out.push_str(".0");
    }
}

impl<'a> Names<'a> {
    fn new(symbols: &'a [String]) -> Names<'a> {
        // The first prefix p such that no model symbol is p followed by digits; past the four
        // usual ones, t_, t__, t___, … (a model has finitely many names, so one is free).
        let taken = |p: &str| {
            symbols
                .iter()
                .any(|s| s.strip_prefix(p).is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit())))
        };
        let prefix = ["t", "tmp", "v_", "w_"]
            .into_iter()
            .map(str::to_string)
            .chain((1..).map(|k| format!("t{}", "_".repeat(k))))
            .find(|p| !taken(p))
            .unwrap_or_default();
        Names { symbols, symbol_set: symbols.iter().map(String::as_str).collect(), temp_prefix: prefix }
    }

    fn temp(&self, prog: &Program, k: u32) -> Ident {
        match prog.names.get(&k) {
            Some(n) if !self.symbol_set.contains(n.as_str()) => Ident::new(n, Span::call_site()),
            _ => format_ident!("{}{}", self.temp_prefix, k as usize),
        }
    }

    /// [`Names::temp`] as text.
    fn write_temp(&self, out: &mut String, prog: &Program, k: u32) {
        match prog.names.get(&k) {
            Some(n) if !self.symbol_set.contains(n.as_str()) => out.push_str(n),
            _ => {
                out.push_str(&self.temp_prefix);
                push_u32(out, k);
            }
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
    /// As `Std`, except `exp`: `<path>(z)`, a function the including crate provides (the
    /// controller's plant takes `crate::math::exp`, glibc's `exp` inlined, with its results;
    /// see [`Interface::plant_math`]).
    StdWithExp(&'static str),
}

impl Math {
    /// `exp`'s path for [`Math::StdWithExp`].
    fn exp_path(self, f: Func) -> Option<&'static str> {
        match self {
            Math::StdWithExp(path) if f == Func::Exp => Some(path),
            _ => None,
        }
    }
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
                    _ => match math.exp_path(*f) {
                        Some(path) => {
                            let segments = path.split("::").map(|s| format_ident!("{}", s));
                            quote!(#(#segments)::*(#a))
                        }
                        None => {
                            let m = format_ident!("{}", f.table().name);
                            quote!(#a.#m())
                        }
                    },
                }
            }
            Op::Abs(a) => {
                let a = o(a);
                match math {
                    Math::Std | Math::StdWithExp(_) => quote!(#a.abs()),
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
                    Math::Std | Math::StdWithExp(_) => quote!(#a.copysign(#b)),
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

/// [`operand`] as text.
fn write_operand(out: &mut String, n: &Names, prog: &Program, o: &Operand) {
    match *o {
        Operand::Temp(k) => n.write_temp(out, prog, k),
        Operand::Sym(k) => out.push_str(&n.symbols[k as usize]),
        Operand::Const(c) => {
            if c < 0.0 {
                out.push_str("(-");
                push_f64(out, c.abs());
                out.push(')');
            } else {
                push_f64(out, c.abs());
            }
        }
    }
}

/// [`value`] as text.
fn value_text(n: &Names, prog: &Program, o: &Operand) -> String {
    let mut out = String::new();
    match *o {
        Operand::Const(c) if c < 0.0 => {
            out.push('-');
            push_f64(&mut out, c.abs());
        }
        _ => write_operand(&mut out, n, prog, o),
    }
    out
}

/// A field value of a function's result literal, for [`fn_text`].
enum Val {
    One(String),
    Array(Vec<String>),
    Matrix(Vec<Vec<String>>),
}

/// An array in a result literal at byte column `col`, `trail` bytes after it up to the next
/// break point: as [`array_text`], but `None` within 2 bytes of the margin (these arrays are
/// not in the unit test's sweep; the snapshots and `text_bodies` cover them).
fn tail_array(out: &mut String, col: usize, trail: usize, inner: &str, items: &[String]) -> Option<()> {
    let one_line = 2 + items.iter().map(String::len).sum::<usize>() + 2 * items.len().saturating_sub(1);
    if (MARGIN - 2..=MARGIN + 2).contains(&(col + one_line + trail)) {
        return None;
    }
    array_text(out, col, trail, inner, items);
    Some(())
}

/// A generated function as prettyplease prints it: `doc`, the attributes, `sig` (the line(s)
/// through `{`), the `let` lines, the body text and the result literal `ty { fields }`; `None`
/// when a line or a layout is too close to prettyplease's limits to be sure.
fn fn_text(doc: &str, sig: &str, lets: &[String], body: &str, ty: &str, fields: &[(&str, Val)]) -> Option<String> {
    let mut o = String::with_capacity(body.len() + 1024);
    doc_line(&mut o, "", doc)?;
    o.push_str("#[inline]\n#[allow(non_snake_case, unused_variables, clippy::all)]\n");
    o.push_str(sig);
    for l in lets {
        if l.len() > TEXT_LINE_MAX {
            return None;
        }
        o.push_str(l);
        o.push('\n');
    }
    o.push_str(body);
    let scalars: Option<Vec<(&str, String)>> = fields
        .iter()
        .map(|(f, v)| match v {
            Val::One(v) => Some((*f, v.clone())),
            _ => None,
        })
        .collect();
    match scalars {
        Some(sc) => {
            let start = o.len();
            struct_lit_text(&mut o, "    ", ty, &sc)?;
            if long_lines(&o[start..]).any(|l| l.len() > TEXT_LINE_MAX) {
                return None;
            }
        }
        None => {
            // Arrays make the literal wider than 34 columns: always broken.
            let _ = writeln!(o, "    {ty} {{");
            for (k, (f, v)) in fields.iter().enumerate() {
                let trail = usize::from(k + 1 < fields.len());
                let start = o.len();
                let _ = write!(o, "        {f}: ");
                let col = o.len() - start;
                match v {
                    Val::One(v) => o.push_str(v),
                    Val::Array(items) => tail_array(&mut o, col, trail, "            ", items)?,
                    Val::Matrix(rows) => {
                        let row_text: Vec<String> = rows
                            .iter()
                            .map(|r| {
                                let mut t = String::new();
                                array_text(&mut t, 0, 0, "", r);
                                t
                            })
                            .collect();
                        let one_line = 2 + row_text.iter().map(String::len).sum::<usize>() + 2 * (rows.len() - 1);
                        if col + one_line + trail <= MARGIN - 3 {
                            o.push_str(&format!("[{}]", row_text.join(", ")));
                        } else if col + one_line + trail >= MARGIN + 3 {
                            o.push_str("[\n");
                            for (i, r) in rows.iter().enumerate() {
                                o.push_str("            ");
                                tail_array(&mut o, 12, usize::from(i + 1 < rows.len()), "                ", r)?;
                                o.push_str(",\n");
                            }
                            o.push_str("        ]");
                        } else {
                            return None;
                        }
                    }
                }
                o.push_str(",\n");
                if long_lines(&o[start..]).any(|l| l.len() > TEXT_LINE_MAX && !l.trim_start().starts_with(['[', ']'])) {
                    return None;
                }
            }
            o.push_str("    }\n");
        }
    }
    o.push_str("}\n");
    Some(o)
}

/// `let Ty { a, b } = param;` of the five argument types, as tokens.
fn destructure_tokens(types: &[VecType], params: [&str; 5]) -> [TokenStream; 5] {
    std::array::from_fn(|i| {
        let (ty, f, param) = (&types[i].ty, types[i].fields(), ident(params[i]));
        quote!(let #ty { #(#f),* } = #param;)
    })
}

fn ident(name: &str) -> Ident {
    Ident::new(name, Span::call_site())
}

/// `    let Ty { a, b } = param;` (prettyplease breaks only lines past the margin).
fn destructure_text(t: &VecType, param: &str) -> String {
    // Pushed piece by piece: no formatting of the type's ident, no joined copy of the names.
    let mut o = String::with_capacity(32 + param.len() + t.names.iter().map(|s| s.len() + 2).sum::<usize>());
    o.push_str("    let ");
    o.push_str(t.name);
    if t.names.is_empty() {
        o.push_str(" {}");
    } else {
        o.push_str(" { ");
        for (i, s) in t.names.iter().enumerate() {
            if i > 0 {
                o.push_str(", ");
            }
            o.push_str(s);
        }
        o.push_str(" }");
    }
    o.push_str(" = ");
    o.push_str(param);
    o.push(';');
    o
}

/// The longest statement line (indentation included) written as text: prettyplease breaks
/// lines only past its margin of 89 columns, so a shorter `let` prints on one line exactly as
/// below. A body with a longer line (long model names) goes through quote and prettyplease.
const TEXT_LINE_MAX: usize = 80;

/// A program's statements as prettyplease prints [`body`]'s tokens in a top-level function
/// (four spaces of indentation, one `let` per line), or `None` when a line would be too long
/// for that to be certain. Printing the straight-line bodies directly is most of the emitter's
/// speed: parsing and unparsing several hundred `let`s is what quote → syn → prettyplease costs.
fn body_text(n: &Names, prog: &Program, math: Math) -> Option<String> {
    use std::fmt::Write;
    // The temps named as outputs, by number: what `Names::write_temp` finds, looked up once
    // per program rather than at each of the temps' uses.
    let mut named: Vec<Option<&str>> = Vec::new();
    for (&k, name) in &prog.names {
        if !n.symbol_set.contains(name.as_str()) {
            if named.len() <= k as usize {
                named.resize(k as usize + 1, None);
            }
            named[k as usize] = Some(name);
        }
    }
    let temp = |out: &mut String, k: u32| match named.get(k as usize).copied().flatten() {
        Some(name) => out.push_str(name),
        None => {
            out.push_str(&n.temp_prefix);
            push_u32(out, k);
        }
    };
    let operand = |out: &mut String, n: &Names, prog: &Program, o: &Operand| match *o {
        Operand::Temp(k) => temp(out, k),
        _ => write_operand(out, n, prog, o),
    };
    let mut out = String::with_capacity(prog.instrs.len() * 32);
    for ins in &prog.instrs {
        let start = out.len();
        out.push_str("    let ");
        temp(&mut out, ins.dst);
        out.push_str(" = ");
        let bin = |out: &mut String, a: &Operand, op: &str, b: &Operand| {
            operand(out, n, prog, a);
            out.push_str(op);
            operand(out, n, prog, b);
        };
        match &ins.op {
            Op::Add(a, b) => bin(&mut out, a, " + ", b),
            Op::Sub(a, b) => bin(&mut out, a, " - ", b),
            Op::Mul(a, b) => bin(&mut out, a, " * ", b),
            Op::Div(a, b) => bin(&mut out, a, " / ", b),
            Op::And(a, b) => bin(&mut out, a, " && ", b),
            Op::Neg(a) => {
                out.push('-');
                operand(&mut out, n, prog, a);
            }
            Op::NonNeg(a, strict) => {
                operand(&mut out, n, prog, a);
                out.push_str(if *strict { " > 0.0" } else { " >= 0.0" });
            }
            Op::Call(f, a) => match (math, f.table().libm) {
                (Math::Libm, Some(name)) => {
                    let _ = write!(out, "libm::{name}(");
                    operand(&mut out, n, prog, a);
                    out.push(')');
                }
                _ => match math.exp_path(*f) {
                    Some(path) => {
                        let _ = write!(out, "{path}(");
                        operand(&mut out, n, prog, a);
                        out.push(')');
                    }
                    None => {
                        operand(&mut out, n, prog, a);
                        let _ = write!(out, ".{}()", f.table().name);
                    }
                },
            },
            Op::Abs(a) => match math {
                Math::Std | Math::StdWithExp(_) => {
                    operand(&mut out, n, prog, a);
                    out.push_str(".abs()");
                }
                Math::Libm => {
                    out.push_str("libm::fabs(");
                    operand(&mut out, n, prog, a);
                    out.push(')');
                }
            },
            Op::CopySign(a, b) => {
                // As `body`: a literal sign source without parentheses.
                let sign = |out: &mut String| match b {
                    Operand::Const(c) if *c < 0.0 => {
                        out.push('-');
                        push_f64(out, c.abs());
                    }
                    _ => operand(out, n, prog, b),
                };
                match math {
                    Math::Std | Math::StdWithExp(_) => {
                        operand(&mut out, n, prog, a);
                        out.push_str(".copysign(");
                        sign(&mut out);
                        out.push(')');
                    }
                    Math::Libm => {
                        out.push_str("libm::copysign(");
                        operand(&mut out, n, prog, a);
                        out.push_str(", ");
                        sign(&mut out);
                        out.push(')');
                    }
                }
            }
        }
        out.push_str(";\n");
        if out.len() - start > TEXT_LINE_MAX + 1 {
            return None;
        }
    }
    Some(out)
}

/// A program body for the token tree: a marker statement, its text kept in `texts` for
/// [`emit`] to put in place of the marker's line after prettyplease, or (see [`body_text`])
/// the tokens themselves.
fn body_or_marker(n: &Names, prog: &Program, math: Math, texts: &mut Vec<(String, String)>) -> TokenStream {
    match body_text(n, prog, math) {
        Some(text) => {
            let marker = format_ident!("__codegen_body_{}__", texts.len());
            texts.push((format!("    {marker};\n"), text));
            quote!(#marker;)
        }
        None => body(n, prog, math),
    }
}

/// What the emitter needs besides the programs: the model type's name and where the `Vector`
/// and `Model` traits live (None: plain structs and functions only, e.g. for a `no_std` crate).
#[derive(Clone, Debug)]
pub struct Interface {
    /// Name of the zero-sized type that names the model (e.g. `Ehs`).
    pub type_name: String,
    /// Path of the module holding the `Vector`, `LawValues` and `Model` traits.
    pub traits: Option<String>,
    /// Where sqrt, exp, … come from.
    pub math: Math,
    /// Where the plant function takes them from, if not from `math`. The plant is the
    /// simulation's right-hand side, evaluated at four different points an RK4 step, where
    /// an inlined `exp` saves the calls; the control functions take e^(…) of one measurement
    /// in several places, which the compiler computes once only as calls of `f64::exp`.
    pub plant_math: Option<Math>,
}

/// The types every generated file defines (besides the model's own).
pub const GENERATED_TYPES: &[&str] =
    &["State", "Params", "Known", "Gains", "Reference", "LawOutput", "Regressors", "Block", "Jacobian", "Lyapunov", "Signals", "Source"];

/// `second_order` → `SecondOrder`.
pub fn camel_case(stem: &str) -> String {
    let mut out = String::new();
    for part in stem.split(|c: char| !c.is_ascii_alphanumeric()).filter(|p| !p.is_empty()) {
        let mut cs = part.chars();
        if let Some(c) = cs.next() {
            out.push(c.to_ascii_uppercase());
            out.extend(cs);
        }
    }
    if out.is_empty() || out.starts_with(|c: char| c.is_ascii_digit()) {
        out.insert_str(0, "Model");
    }
    out
}

/// One generated named vector: a struct of `f64` fields with its name tables and conversions.
struct VecType<'a> {
    ty: Ident,
    /// `ty` as text.
    name: &'static str,
    doc: String,
    /// The declarations' names and docs, borrowed (not copied).
    names: Vec<&'a str>,
    docs: Vec<&'a str>,
}

impl<'a> VecType<'a> {
    fn new(ty: &'static str, doc: String, decls: &'a [crate::model::Decl]) -> VecType<'a> {
        VecType {
            ty: Ident::new(ty, Span::call_site()),
            name: ty,
            doc,
            names: decls.iter().map(|d| d.name.as_str()).collect(),
            docs: decls.iter().map(|d| d.doc.as_str()).collect(),
        }
    }

    fn fields(&self) -> Vec<Ident> {
        self.names.iter().map(|s| Ident::new(s, Span::call_site())).collect()
    }

    fn tokens(&self, traits: Option<&TokenStream>) -> TokenStream {
        let ty = &self.ty;
        let doc = &self.doc;
        let n = self.names.len();
        let fields = self.fields();
        let field_docs: Vec<String> = self
            .names
            .iter()
            .zip(&self.docs)
            .map(|(s, d)| if d.is_empty() { format!(" `{s}`") } else { format!(" {d}") })
            .collect();
        let names = &self.names;
        let docs = &self.docs;
        let idx: Vec<usize> = (0..n).collect();
        // Without fields, `set`'s value, `from_fn`'s closure and `from_array`'s array go unread.
        let allow_empty = (n == 0).then(|| quote!(#[allow(unused_variables, unused_mut)]));
        let imp = traits.map(|t| {
            quote! {
                #allow_empty
                impl #t::Vector for #ty {
                    const N: usize = #n;
                    const NAMES: &'static [&'static str] = &#ty::NAMES;
                    const DOCS: &'static [&'static str] = &#ty::DOCS;
                    #[inline]
                    fn get(&self, i: usize) -> f64 {
                        match i { #(#idx => self.#fields,)* _ => f64::NAN }
                    }
                    #[inline]
                    fn set(&mut self, i: usize, v: f64) {
                        match i { #(#idx => self.#fields = v,)* _ => {} }
                    }
                    #[inline]
                    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {
                        #ty { #(#fields: f(#idx)),* }
                    }
                }
            }
        });
        quote! {
            #[doc = #doc]
            #[derive(Clone, Copy, Debug, Default, PartialEq)]
            #[allow(non_snake_case)]
            pub struct #ty {
                #(#[doc = #field_docs] pub #fields: f64,)*
            }
            #[allow(non_snake_case)]
            #allow_empty
            impl #ty {
                /// Number of fields.
                pub const N: usize = #n;
                /// Field names, in the model's declaration order (states: chain order).
                pub const NAMES: [&'static str; #n] = [#(#names),*];
                /// The `///` doc comment of each name in the model file ("" if none).
                pub const DOCS: [&'static str; #n] = [#(#docs),*];
                /// The fields in [`Self::NAMES`] order.
                #[inline]
                pub const fn to_array(&self) -> [f64; #n] {
                    [#(self.#fields),*]
                }
                /// From values in [`Self::NAMES`] order.
                #[inline]
                pub const fn from_array(a: [f64; #n]) -> Self {
                    #ty { #(#fields: a[#idx]),* }
                }
            }
            #imp
        }
    }

    /// [`VecType::tokens`] as prettyplease prints them, or `None` where that is not certain
    /// (a doc [`doc_line`] does not print, a long line [`lines_fit`] rejects); `traits` is the
    /// path as text. Parsing and unparsing these items was two thirds of the emitter's time.
    fn text(&self, traits: Option<&str>) -> Option<String> {
        let ty = self.name;
        let n = self.names.len();
        let mut o = String::with_capacity(512 + n * 400);
        doc_line(&mut o, "", &self.doc)?;
        o.push_str("#[derive(Clone, Copy, Debug, Default, PartialEq)]\n#[allow(non_snake_case)]\n");
        if n == 0 {
            let _ = writeln!(o, "pub struct {ty} {{}}");
        } else {
            let _ = writeln!(o, "pub struct {ty} {{");
            for (s, d) in self.names.iter().zip(&self.docs) {
                if d.is_empty() {
                    o.push_str("    /// `");
                    o.push_str(s);
                    o.push_str("`\n");
                } else {
                    // `doc_line(&mut o, "    ", &format!(" {d}"))` without the copy: a leading
                    // space is neither `/` nor a control character.
                    if d.chars().any(char::is_control) {
                        return None;
                    }
                    o.push_str("    ///");
                    let d = d.trim_end_matches(' ');
                    if !d.is_empty() {
                        o.push(' ');
                        o.push_str(d);
                    }
                    o.push('\n');
                }
                o.push_str("    pub ");
                o.push_str(s);
                o.push_str(": f64,\n");
            }
            o.push_str("}\n");
        }
        let allow_empty = if n == 0 { "#[allow(unused_variables, unused_mut)]\n" } else { "" };
        let _ = write!(
            o,
            "#[allow(non_snake_case)]\n{allow_empty}impl {ty} {{\n    /// Number of fields.\n    pub const N: usize = {n}usize;\n    \
             /// Field names, in the model's declaration order (states: chain order).\n"
        );
        let names: Vec<String> = self.names.iter().map(|s| str_lit(s)).collect();
        let docs: Vec<String> = self.docs.iter().map(|s| str_lit(s)).collect();
        for (label, items) in [("NAMES", &names), ("DOCS", &docs)] {
            if label == "DOCS" {
                o.push_str("    /// The `///` doc comment of each name in the model file (\"\" if none).\n");
            }
            let start = o.len();
            let _ = write!(o, "    pub const {label}: [&'static str; {n}usize] = ");
            let col = o.len() - start;
            array_text(&mut o, col, 1, "        ", items);
            o.push_str(";\n");
        }
        let _ = write!(
            o,
            "    /// The fields in [`Self::NAMES`] order.\n    #[inline]\n    pub const fn to_array(&self) -> [f64; {n}usize] {{\n        "
        );
        let selfs: Vec<String> = self.names.iter().map(|s| format!("self.{s}")).collect();
        array_text(&mut o, 8, 0, "            ", &selfs);
        let _ = write!(
            o,
            "\n    }}\n    /// From values in [`Self::NAMES`] order.\n    #[inline]\n    pub const fn from_array(a: [f64; {n}usize]) -> Self {{\n"
        );
        let from = |f: &str| -> Vec<(&str, String)> {
            self.names.iter().enumerate().map(|(i, &s)| (s, format!("{f}[{i}usize]"))).collect()
        };
        struct_lit_text(&mut o, "        ", &ty, &from("a"))?;
        o.push_str("    }\n}\n");
        if let Some(t) = traits {
            let _ = write!(
                o,
                "{allow_empty}impl {t}::Vector for {ty} {{\n    const N: usize = {n}usize;\n    \
                 const NAMES: &'static [&'static str] = &{ty}::NAMES;\n    \
                 const DOCS: &'static [&'static str] = &{ty}::DOCS;\n    \
                 #[inline]\n    fn get(&self, i: usize) -> f64 {{\n        match i {{\n"
            );
            for (i, s) in self.names.iter().enumerate() {
                o.push_str("            ");
                push_u32(&mut o, i as u32);
                o.push_str("usize => self.");
                o.push_str(s);
                o.push_str(",\n");
            }
            o.push_str(
                "            _ => f64::NAN,\n        }\n    }\n    #[inline]\n    fn set(&mut self, i: usize, v: f64) {\n        match i {\n",
            );
            for (i, s) in self.names.iter().enumerate() {
                o.push_str("            ");
                push_u32(&mut o, i as u32);
                o.push_str("usize => self.");
                o.push_str(s);
                o.push_str(" = v,\n");
            }
            o.push_str(
                "            _ => {}\n        }\n    }\n    #[inline]\n    fn from_fn(mut f: impl FnMut(usize) -> f64) -> Self {\n",
            );
            let fs: Vec<(&str, String)> =
                self.names.iter().enumerate().map(|(i, &s)| (s, format!("f({i}usize)"))).collect();
            struct_lit_text(&mut o, "        ", &ty, &fs)?;
            o.push_str("    }\n}\n");
        }
        lines_fit(&o).then_some(o)
    }

    /// The item text ([`VecType::text`]) behind a marker item, else the tokens.
    fn item(
        &self,
        traits: Option<&TokenStream>,
        traits_text: Option<&str>,
        texts: &mut Vec<(String, String)>,
    ) -> TokenStream {
        let text = match (traits, traits_text) {
            (Some(_), None) => None,
            _ => self.text(traits_text),
        };
        match text {
            Some(t) => item_marker(t, texts),
            None => self.tokens(traits),
        }
    }
}

/// The `Vector` and `LawValues` impls of `LawOutput` and the `Model` impl of the model type,
/// as prettyplease prints their tokens in [`emit`] (`None` if a line is long enough to break).
#[allow(clippy::too_many_arguments)] // one call site, the values [`emit`] already has
fn trait_impls_text(
    t: &str,
    ty_name: &str,
    model_name: &str,
    source_label: &str,
    (input_name, input_doc): (&str, &str),
    na: usize,
    order: usize,
    regression_ok: bool,
) -> Option<String> {
    let nout = na + order + 2;
    let mut o = String::with_capacity(4096);
    let _ = write!(
        o,
        "impl {t}::Vector for LawOutput {{\n    const N: usize = {nout}usize;\n    \
         const NAMES: &'static [&'static str] = &LawOutput::NAMES;\n    \
         const DOCS: &'static [&'static str] = &[\"\"; {nout}usize];\n    \
         #[inline]\n    fn get(&self, i: usize) -> f64 {{\n        match i {{\n"
    );
    let arms = |o: &mut String, set: &str| {
        for i in 0..na {
            let _ = writeln!(o, "            {i}usize => self.alpha[{i}usize]{set},");
        }
        for i in 0..order {
            let _ = writeln!(o, "            {}usize => self.e[{i}usize]{set},", na + i);
        }
        let _ = writeln!(o, "            {}usize => self.u{set},", na + order);
        let _ = writeln!(o, "            {}usize => self.d{set},", na + order + 1);
    };
    arms(&mut o, "");
    o.push_str(
        "            _ => f64::NAN,\n        }\n    }\n    #[inline]\n    fn set(&mut self, i: usize, v: f64) {\n        match i {\n",
    );
    arms(&mut o, " = v");
    o.push_str("            _ => {}\n        }\n    }\n}\n");
    let _ = writeln!(o, "impl {t}::LawValues for LawOutput {{");
    for (f, ty) in [("u", "f64"), ("d", "f64"), ("d0", "f64"), ("domain_ok", "bool")] {
        let _ = write!(o, "    #[inline]\n    fn {f}(&self) -> {ty} {{\n        self.{f}\n    }}\n");
    }
    for f in ["alpha", "e"] {
        let _ = write!(
            o,
            "    #[inline]\n    fn {f}(&self, i: usize) -> f64 {{\n        match self.{f}.get(i) {{\n            \
             Some(v) => *v,\n            None => f64::NAN,\n        }}\n    }}\n"
        );
    }
    o.push_str("}\n");
    let (name, source, input, input_doc) =
        (str_lit(model_name), str_lit(source_label), str_lit(input_name), str_lit(input_doc));
    let _ = write!(
        o,
        "impl {t}::Model for {ty_name} {{\n    const NAME: &'static str = {name};\n    \
         const SOURCE: &'static str = {source};\n    const INPUT: &'static str = {input};\n    \
         const INPUT_DOC: &'static str = {input_doc};\n    \
         const ORDER: usize = {order}usize;\n    type State = State;\n    type Params = Params;\n    \
         type Known = Known;\n    type Gains = Gains;\n    type Reference = Reference;\n    \
         type Output = LawOutput;\n    #[inline]\n    \
         fn law(x: State, th: Params, k: Known, g: Gains, r: Reference) -> LawOutput {{\n        \
         law(x, th, k, g, r)\n    }}\n    #[inline]\n    \
         fn plant(x: State, th: Params, k: Known, u: f64) -> State {{\n        plant(x, th, k, u)\n    }}\n    \
         type Regressors = Regressors;\n    type Signals = Signals;\n    type Jacobian = Jacobian;\n    \
         const BLOCKS: &'static [{t}::RegressionBlock] = BLOCKS;\n    \
         const REGRESSION_ERROR: Option<&'static str> = REGRESSION_ERROR;\n    \
         const SOURCES: &'static [{t}::RegressorSource] = SOURCES;\n    \
         const STATE_SIGNALS: &'static [usize] = STATE_SIGNALS;\n    \
         const SIGNAL_USES_INPUT: &'static [bool] = SIGNAL_USES_INPUT;\n"
    );
    o.push_str(if regression_ok {
        "    #[inline]\n    fn regressors(x: State, k: Known, u: f64) -> Regressors {\n        regressors(x, k, u)\n    }\n    \
         #[inline]\n    fn signals(x: State, k: Known, u: f64) -> Signals {\n        signals(x, k, u)\n    }\n"
    } else {
        "    fn regressors(_x: State, _k: Known, _u: f64) -> Regressors {\n        Regressors {}\n    }\n    \
         fn signals(_x: State, _k: Known, _u: f64) -> Signals {\n        Signals {}\n    }\n"
    });
    o.push_str(
        "    #[inline]\n    fn jacobian(x: State, th: Params, k: Known, u: f64) -> Jacobian {\n        \
         jacobian(x, th, k, u)\n    }\n    #[inline]\n    fn lyapunov(\n        x: State,\n        th: Params,\n        \
         k: Known,\n        g: Gains,\n        r: Reference,\n        u: f64,\n    ) -> Lyapunov {\n        \
         lyapunov(x, th, k, g, r, u)\n    }\n}\n",
    );
    // The fixed lines are known to print as written (the snapshots hold them); only the lines
    // with the traits path or the type's name could pass the margin.
    o.lines().filter(|l| l.contains(t) || l.contains(ty_name)).all(lines_fit).then_some(o)
}

/// `INPUT`, `LawOutput` and its `NAMES`, as prettyplease prints their tokens in [`emit`].
fn law_output_text(doc_input: &str, input_name: &str, na: usize, order: usize, out_names: &[String]) -> Option<String> {
    let mut o = String::with_capacity(1536);
    doc_line(&mut o, "", doc_input)?;
    let _ = write!(
        o,
        "pub const INPUT: &str = {};\n\
         /// What [`law`] returns; raw values (no checks beyond `domain_ok`).\n\
         #[derive(Clone, Copy, Debug, Default, PartialEq)]\n\
         pub struct LawOutput {{\n    \
         /// The input that solves the last backstepping equation.\n    pub u: f64,\n    \
         /// Virtual controls α1..α(n−1) (desired x2..xn).\n    pub alpha: [f64; {na}usize],\n    \
         /// Errors e1 = x1 − r0, e(i+1) = x(i+1) − αi.\n    pub e: [f64; {order}usize],\n    \
         /// Coefficient of u in the last equation; u = −c0/D, singular as D → 0.\n    pub d: f64,\n    \
         /// ∂f_n/∂u, the input's gain in the model: the scale against which D is singular.\n    pub d0: f64,\n    \
         /// Every sqrt argument was ≥ 0 and every ln argument > 0.\n    pub domain_ok: bool,\n}}\n\
         impl LawOutput {{\n    /// Column names of the values: alpha1.., e1.., u, D.\n",
        str_lit(input_name)
    );
    let start = o.len();
    let _ = write!(o, "    pub const NAMES: [&'static str; {}usize] = ", out_names.len());
    let col = o.len() - start;
    let names: Vec<String> = out_names.iter().map(|s| str_lit(s)).collect();
    array_text(&mut o, col, 1, "        ", &names);
    o.push_str(";\n}\n");
    // `pub const INPUT: &str = "…";` has no break point, however long.
    let input_line = o.lines().position(|l| l.starts_with("pub const INPUT")).unwrap_or(0);
    o.lines().enumerate().all(|(i, l)| i == input_line || lines_fit(l)).then_some(o)
}

/// `Block`, `BLOCKS` and `REGRESSION_ERROR` (with traits at `t`), as prettyplease prints the
/// tokens of [`derived_items`]; `blocks` holds each block's states and parameters as literals.
fn regression_consts_text(
    t: &str,
    doc_blocks: &str,
    blocks: &[(Vec<String>, Vec<String>)],
    doc_error: &str,
    error: Option<&String>,
) -> Option<String> {
    let mut o = String::with_capacity(1024);
    let _ = write!(
        o,
        "/// Equations coupled by shared parameters: one least-squares estimator for all of them.\n\
         pub type Block = {t}::RegressionBlock;\n"
    );
    doc_line(&mut o, "", doc_blocks)?;
    if blocks.is_empty() {
        o.push_str("pub const BLOCKS: &[Block] = &[];\n");
    } else {
        // A `Block` literal is wider than 34 columns: broken, and so is the array.
        o.push_str("pub const BLOCKS: &[Block] = &[\n");
        for (states, params) in blocks {
            o.push_str("    Block {\n        states: &");
            tail_array(&mut o, 17, 1, "            ", states)?;
            o.push_str(",\n        params: &");
            tail_array(&mut o, 17, 0, "            ", params)?;
            o.push_str(",\n    },\n");
        }
        o.push_str("];\n");
    }
    doc_line(&mut o, "", doc_error)?;
    match error {
        None => o.push_str("pub const REGRESSION_ERROR: Option<&str> = None;\n"),
        Some(e) => {
            let lit = str_lit(e);
            let head = "pub const REGRESSION_ERROR: Option<&str> = Some(";
            let one_line = head.len() + lit.len() + 2;
            if one_line + 3 <= MARGIN {
                let _ = writeln!(o, "{head}{lit});");
            } else if one_line >= MARGIN + 3 {
                let _ = writeln!(o, "{head}\n    {lit},\n);");
            } else {
                return None;
            }
        }
    }
    lines_fit(&o).then_some(o)
}

/// `Jacobian` and its `JacobianValues` impl (traits at `t`), as prettyplease prints them.
fn jacobian_ty_text(t: &str, doc_jac: &str, doc_dfdu: &str, order: usize) -> Option<String> {
    let mut o = String::with_capacity(1024);
    doc_line(&mut o, "", doc_jac)?;
    let _ = write!(
        o,
        "#[derive(Clone, Copy, Debug, Default, PartialEq)]\npub struct Jacobian {{\n    \
         /// `dfdx[i][j]` = ∂f_i/∂x_j (row i: equation i, in chain order).\n    \
         pub dfdx: [[f64; {order}usize]; {order}usize],\n"
    );
    doc_line(&mut o, "    ", doc_dfdu)?;
    let _ = write!(
        o,
        "    pub dfdu: [f64; {order}usize],\n}}\nimpl {t}::JacobianValues for Jacobian {{\n    #[inline]\n    \
         fn dfdx(&self, i: usize, j: usize) -> f64 {{\n        match self.dfdx.get(i) {{\n            \
         Some(row) => {{\n                match row.get(j) {{\n                    Some(v) => *v,\n                    \
         None => f64::NAN,\n                }}\n            }}\n            None => f64::NAN,\n        }}\n    }}\n    \
         #[inline]\n    fn dfdu(&self, i: usize) -> f64 {{\n        match self.dfdu.get(i) {{\n            \
         Some(v) => *v,\n            None => f64::NAN,\n        }}\n    }}\n}}\n"
    );
    lines_fit(&o).then_some(o)
}

/// `Source` (its item `source_ty`), `SOURCES`, `STATE_SIGNALS` and `SIGNAL_USES_INPUT`.
fn signal_consts_tokens(
    source_ty: TokenStream,
    (doc_sources, sources): (&str, &[Source]),
    (doc_state_signals, state_signals): (&str, &[usize]),
    (doc_uses_input, uses_input): (&str, &[bool]),
) -> TokenStream {
    let sources = sources.iter().map(|s| match *s {
        Source::Constant(c) => {
            let l = Literal::f64_unsuffixed(c.abs());
            if c.is_sign_negative() { quote!(Source::Constant(-#l)) } else { quote!(Source::Constant(#l)) }
        }
        Source::Signal { index, negated } => quote!(Source::Signal { index: #index, negated: #negated }),
    });
    quote! {
        #source_ty

        #[doc = #doc_sources]
        pub const SOURCES: &[Source] = &[#(#sources),*];

        #[doc = #doc_state_signals]
        pub const STATE_SIGNALS: &[usize] = &[#(#state_signals),*];

        #[doc = #doc_uses_input]
        pub const SIGNAL_USES_INPUT: &[bool] = &[#(#uses_input),*];
    }
}

/// `Source`, `SOURCES`, `STATE_SIGNALS` and `SIGNAL_USES_INPUT` (traits at `t`), as
/// prettyplease prints the tokens of [`derived_items`]; `None` for a layout too close to the
/// margin to be sure, or an integer or bool array that would wrap (prettyplease fills those).
fn signal_consts_text(
    t: &str,
    (doc_sources, sources): (&str, &[Source]),
    (doc_state_signals, state_signals): (&str, &[usize]),
    (doc_uses_input, uses_input): (&str, &[bool]),
) -> Option<String> {
    let mut o = String::with_capacity(256 + sources.len() * 64);
    let _ = write!(
        o,
        "/// Where a regressor value comes from: a constant or ± a signal of [`Signals`].\n\
         pub type Source = {t}::RegressorSource;\n"
    );
    doc_line(&mut o, "", doc_sources)?;
    let head = "pub const SOURCES: &[Source] = &";
    let items: Vec<String> = sources
        .iter()
        .map(|s| match *s {
            Source::Constant(c) => {
                let sign = if c.is_sign_negative() { "-" } else { "" };
                format!("Source::Constant({sign}{})", Literal::f64_unsuffixed(c.abs()))
            }
            Source::Signal { index, negated } => {
                format!("Source::Signal {{ index: {index}usize, negated: {negated} }}")
            }
        })
        .collect();
    let one_line = 2 + items.iter().map(String::len).sum::<usize>() + 2 * items.len().saturating_sub(1);
    let width = head.len() + one_line + 1;
    let signal = sources.iter().any(|s| matches!(s, Source::Signal { .. }));
    o.push_str(head);
    if items.is_empty() || (!signal && width + 2 < MARGIN) {
        array_text(&mut o, head.len(), 1, "    ", &items);
        o.push_str(";\n");
    } else if width > MARGIN + 2 {
        // One element a line; a `Signal` literal is wider than 34 columns, so broken too.
        o.push_str("[\n");
        for (s, item) in sources.iter().zip(&items) {
            match *s {
                Source::Signal { index, negated } => {
                    let _ = write!(
                        o,
                        "    Source::Signal {{\n        index: {index}usize,\n        negated: {negated},\n    }},\n"
                    );
                }
                Source::Constant(_) => {
                    let _ = writeln!(o, "    {item},");
                }
            }
        }
        o.push_str("];\n");
    } else {
        return None;
    }
    // Integer and bool arrays: one line, or left to prettyplease (it fills them).
    let mut simple = |doc: &str, head: &str, items: Vec<String>| -> Option<()> {
        doc_line(&mut o, "", doc)?;
        let one_line = 2 + items.iter().map(String::len).sum::<usize>() + 2 * items.len().saturating_sub(1);
        if head.len() + one_line + 1 + 2 >= MARGIN {
            return None;
        }
        let _ = writeln!(o, "{head}[{}];", items.join(", "));
        Some(())
    };
    simple(
        doc_state_signals,
        "pub const STATE_SIGNALS: &[usize] = &",
        state_signals.iter().map(|i| format!("{i}usize")).collect(),
    )?;
    simple(
        doc_uses_input,
        "pub const SIGNAL_USES_INPUT: &[bool] = &",
        uses_input.iter().map(bool::to_string).collect(),
    )?;
    lines_fit(&o).then_some(o)
}

/// The file when `tokens` are marker items only ([`item_marker`]): their texts in order; else
/// the tokens as they were (consumed, not cloned: the marker items read are rebuilt).
fn only_markers(tokens: TokenStream, texts: &[(String, String)]) -> Result<String, TokenStream> {
    use proc_macro2::TokenTree;
    let mut out = String::with_capacity(texts.iter().map(|(_, t)| t.len()).sum());
    let mut read: Vec<usize> = Vec::new();
    let mut it = tokens.into_iter();
    while let Some(tt) = it.next() {
        let triple = (tt, it.next(), it.next());
        let k = match &triple {
            (TokenTree::Ident(kw), Some(TokenTree::Ident(m)), Some(TokenTree::Punct(p)))
                if kw == "struct" && p.as_char() == ';' =>
            {
                let k = m.to_string().strip_prefix("__codegen_text_").and_then(|m| m.strip_suffix("__")?.parse().ok());
                k.filter(|&k: &usize| k < texts.len())
            }
            _ => None,
        };
        match k {
            Some(k) => {
                out.push_str(&texts[k].1);
                read.push(k);
            }
            None => {
                let (a, b, c) = triple;
                let mut all: TokenStream = read.iter().flat_map(|&k| marker_tokens(&texts[k].0)).collect();
                all.extend([Some(a), b, c].into_iter().flatten());
                all.extend(it);
                return Err(all);
            }
        }
    }
    Ok(out)
}

/// A marker item standing for `text` (a whole item, printed at the top level), put in its
/// place by [`emit`] after prettyplease.
fn item_marker(text: String, texts: &mut Vec<(String, String)>) -> TokenStream {
    // `struct __codegen_text_{k}__;\n` and the tokens of `quote!(struct #marker;)`, without
    // the formatting machinery.
    let mut line = String::with_capacity(32);
    line.push_str("struct __codegen_text_");
    push_u32(&mut line, texts.len() as u32);
    line.push_str("__;\n");
    let tokens = marker_tokens(&line);
    texts.push((line, text));
    tokens.into_iter().collect()
}

/// The tokens of a marker item from its line (`struct __codegen_text_{k}__;\n`).
fn marker_tokens(line: &str) -> [proc_macro2::TokenTree; 3] {
    use proc_macro2::{Punct, Spacing, TokenTree};
    let marker = Ident::new(&line["struct ".len()..line.len() - ";\n".len()], Span::call_site());
    [
        TokenTree::Ident(Ident::new("struct", Span::call_site())),
        TokenTree::Ident(marker),
        TokenTree::Punct(Punct::new(';', Spacing::Alone)),
    ]
}

/// prettyplease's margin: a group (array, struct literal) prints on one line when it ends by
/// this column (in bytes), and breaks otherwise.
const MARGIN: usize = 89;

/// A `///` line as prettyplease prints `#[doc = " …"]`, or `None` for a doc it prints some
/// other way (a newline or control character, a leading `/`).
fn doc_line(out: &mut String, indent: &str, doc: &str) -> Option<()> {
    if doc.starts_with('/') || doc.chars().any(char::is_control) {
        return None;
    }
    out.push_str(indent);
    out.push_str("///");
    out.push_str(doc.trim_end_matches(' '));
    out.push('\n');
    Some(())
}

/// `items` as an array expression starting at byte column `col` (the line so far is printed),
/// by prettyplease's rule for arrays of non-literal or string elements: one line when it ends by
/// the margin, the `trail` bytes after it up to the next break point included (the `;` of a
/// `const`), else one element a line (`inner`: their indentation). The unit test
/// `vec_type_text_is_prettyplease_formatting` checks every length across the margin.
fn array_text(out: &mut String, col: usize, trail: usize, inner: &str, items: &[String]) {
    if items.is_empty() {
        out.push_str("[]");
        return;
    }
    let one_line = 2 + items.iter().map(String::len).sum::<usize>() + 2 * (items.len() - 1);
    if col + one_line + trail <= MARGIN {
        out.push('[');
        for (i, it) in items.iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            out.push_str(it);
        }
        out.push(']');
    } else {
        out.push_str("[\n");
        for it in items {
            out.push_str(inner);
            out.push_str(it);
            out.push_str(",\n");
        }
        out.push_str(&inner[4..]);
        out.push(']');
    }
}

/// A struct literal `ty { f: v, … }` alone on its line at indentation `indent`: prettyplease
/// breaks it, one field a line, when it is wider than 34 columns (through the space before
/// `}`) or does not fit; `None` in the one case not worth the care (narrow but past the margin).
fn struct_lit_text<F: AsRef<str>>(out: &mut String, indent: &str, ty: &str, fields: &[(F, String)]) -> Option<()> {
    out.push_str(indent);
    out.push_str(ty);
    if fields.is_empty() {
        out.push_str(" {}\n");
        return Some(());
    }
    // Through the space before `}`: the width prettyplease compares with 34.
    let width = ty.len()
        + 4
        + fields.iter().map(|(f, v)| f.as_ref().len() + 2 + v.len()).sum::<usize>()
        + 2 * (fields.len() - 1);
    if width <= 34 && indent.len() + width <= MARGIN {
        out.push_str(" { ");
        for (i, (f, v)) in fields.iter().enumerate() {
            if i > 0 {
                out.push_str(", ");
            }
            out.push_str(f.as_ref());
            out.push_str(": ");
            out.push_str(v);
        }
        out.push_str(" }\n");
    } else if width > 34 {
        out.push_str(" {\n");
        for (f, v) in fields {
            out.push_str(indent);
            out.push_str("    ");
            out.push_str(f.as_ref());
            out.push_str(": ");
            out.push_str(v);
            out.push_str(",\n");
        }
        out.push_str(indent);
        out.push_str("}\n");
    } else {
        return None;
    }
    Some(())
}

/// Whether every line of `text` that prettyplease could break is short enough that it does
/// not: doc comments and string-literal array elements have no break points, and arrays are
/// laid out by [`array_text`] by prettyplease's own rule.
fn lines_fit(text: &str) -> bool {
    long_lines(text).all(|l| {
        if l.len() <= TEXT_LINE_MAX {
            return true;
        }
        let t = l.trim_start();
        t.starts_with("///")
            || (t.starts_with('"') && t.ends_with("\","))
            || (t.starts_with("pub const ") && t.ends_with("];"))
            || (t.starts_with("[self.") && t.ends_with(']'))
    })
}

/// The lines of `text`, as `str::lines` gives them, that may be longer than [`TEXT_LINE_MAX`]:
/// all such lines, none of at most that many bytes with its line ending. The texts are long and
/// nearly all their lines short: a window of that many bytes is skipped at once when a newline
/// ends it, instead of each line being visited.
fn long_lines(text: &str) -> impl Iterator<Item = &str> {
    let b = text.as_bytes();
    let mut s = 0;
    std::iter::from_fn(move || {
        while b.len() - s > TEXT_LINE_MAX {
            // Every line begun before the last newline among the next TEXT_LINE_MAX + 1 bytes
            // ends by it.
            match b[s..=s + TEXT_LINE_MAX].iter().rposition(|&c| c == b'\n') {
                Some(p) => s += p + 1,
                None => {
                    let e = b[s..].iter().position(|&c| c == b'\n').map_or(b.len(), |p| s + p);
                    let line = &text[s..e];
                    s = (e + 1).min(b.len());
                    // As `lines`, which strips a `\r\n` ending (not a final lone `\r`).
                    return Some(if e < b.len() { line.strip_suffix('\r').unwrap_or(line) } else { line });
                }
            }
        }
        None
    })
}

/// The scheduled programs of one model, as [`emit`] prints them.
pub struct Programs<'a> {
    /// Outputs `alpha1.., e1.., d, u, d0` ([`crate::program_outputs`]).
    pub law: &'a Program,
    /// Outputs `f1..fn`.
    pub plant: &'a Program,
    /// The regression form, or the one-line error (`file:line:col: …`) that says why the
    /// model is not linear in its estimates.
    pub regression: Result<&'a Regression, String>,
    /// Outputs `dfdx_{i}_{j}`, `dfdu_{i}` ([`crate::linearise`]).
    pub jacobian: &'a Program,
    /// Outputs `v`, `v_dot` ([`crate::lyapunov`]).
    pub monitor: &'a Program,
}

/// A value in a struct or array literal: an operand, a negative literal without parentheses.
fn value(n: &Names, prog: &Program, o: &Operand) -> TokenStream {
    match *o {
        Operand::Const(c) if c < 0.0 => {
            let l = Literal::f64_unsuffixed(c.abs());
            quote!(-#l)
        }
        _ => operand(n, prog, o),
    }
}

/// `// name: ops …, divisions …, sqrt …, transcendental …; critical path ≈ … cycles`
fn stats_line(name: &str, prog: &Program) -> String {
    let s = prog.stats();
    format!(
        "// {name}: ops {}, divisions {}, sqrt {}, transcendental {}; critical path ≈ {} cycles\n",
        s.ops, s.divisions, s.sqrt, s.transcendental, s.critical_path
    )
}

/// The whole generated file for a model: named types, `law`, `plant`, `regressors` (or
/// `REGRESSION_ERROR`), `jacobian` and `lyapunov`, and (with `Interface::traits`) the
/// `Vector`, `LawValues`, `JacobianValues` and `Model` implementations.
pub fn emit(model: &Model, source_label: &str, symbols: &[String], programs: &Programs, iface: &Interface) -> String {
    let (law, plant) = (programs.law, programs.plant);
    let math = iface.math;
    let n = Names::new(symbols);
    let order = model.order();
    let na = order - 1;
    let input_name = model.input.name.clone();
    let ref_decls: Vec<crate::model::Decl> = (0..=order)
        .map(|k| crate::model::Decl {
            name: format!("r{k}"),
            loc: Default::default(),
            doc: if k == 0 {
                format!("r0 = {}d, the desired `{}`", model.states[0].name, model.states[0].name)
            } else {
                format!("r{k} = d^{k}r0/dt^{k}")
            },
        })
        .collect();
    let types = [
        VecType::new("State", format!(" State x of `{source_label}`, in chain order."), &model.states),
        VecType::new(
            "Params",
            format!(
                " Estimated parameters θ of `{source_label}`: true values in a plant, estimates θ̂ in a controller."
            ),
            &model.estimated,
        ),
        VecType::new("Known", format!(" Constants of `{source_label}` the controller knows."), &model.known),
        VecType::new(
            "Gains",
            format!(" Backstepping gains ρ of `{source_label}`, one per state (V = Σ eᵢ²/(2ρᵢ))."),
            &model.gains,
        ),
        VecType::new("Reference", " The reference r0 and its time derivatives r1..rn.".to_string(), &ref_decls),
    ];
    // Parsed once: the tokens and the text below both need to know whether it is a path.
    let traits_path: Option<(&String, Option<syn::Path>)> =
        iface.traits.as_ref().map(|t| (t, syn::parse_str::<syn::Path>(t).ok()));
    let traits: Option<TokenStream> =
        traits_path.as_ref().map(|(_, p)| p.as_ref().map(|p| quote!(#p)).unwrap_or_else(|| quote!(crate::model)));
    // The path as text for the items printed directly: a plain `a::b` path prints as written;
    // anything else (spaces, generics) leaves those items to quote and prettyplease.
    let traits_text: Option<&str> = match &traits_path {
        Some((_, None)) => Some("crate::model"),
        Some((t, Some(_))) => t
            .split("::")
            .enumerate()
            .all(|(i, seg)| {
                (i == 0 && seg.is_empty())
                    || seg.starts_with(|c: char| !c.is_ascii_digit())
                        && seg.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
            })
            .then_some(t.as_str()),
        _ => None,
    };
    let mut texts: Vec<(String, String)> = Vec::new();
    let type_defs: Vec<TokenStream> = types.iter().map(|t| t.item(traits.as_ref(), traits_text, &mut texts)).collect();
    // The tokens below are built only for an item that is not printed as text (closures).
    let (p_x, p_th, p_k, p_g, p_r) = ("in_x", "in_theta", "in_known", "in_rho", "in_r");
    let lets_tokens = || destructure_tokens(&types, [p_x, p_th, p_k, p_g, p_r]);
    let input = || Ident::new(&input_name, Span::call_site());

    let out = |name: &str, prog: &Program| -> TokenStream {
        prog.outputs
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, o)| operand(&n, prog, o))
            .unwrap_or_else(|| quote!(f64::NAN))
    };

    let doc_law = format!(
        " The backstepping law of `{source_label}`: {input_name}, α1..α{na}, e1..e{order} and D = ∂(last equation)/∂{input_name}."
    );
    let doc_plant = format!(" Right-hand side dx/dt = f(x, θ, {input_name}) of `{source_label}`.");
    let out_text = |name: &str, prog: &Program| -> String {
        match prog.outputs.iter().find(|(k, _)| k == name) {
            Some((_, o)) => {
                let mut s = String::new();
                write_operand(&mut s, &n, prog, o);
                s
            }
            None => "f64::NAN".to_string(),
        }
    };
    let lets = |k: usize| -> Vec<String> {
        ["in_x", "in_theta", "in_known", "in_rho", "in_r"][..k]
            .iter()
            .zip(&types)
            .map(|(p, t)| destructure_text(t, p))
            .collect()
    };
    let law_text = body_text(&n, law, math).and_then(|body| {
        let domain = match &law.domain {
            Some(o) => {
                let mut s = String::new();
                write_operand(&mut s, &n, law, o);
                s
            }
            None => "true".to_string(),
        };
        let fields = [
            ("u", Val::One(out_text("u", law))),
            ("alpha", Val::Array((1..=na).map(|i| out_text(&format!("alpha{i}"), law)).collect())),
            ("e", Val::Array((1..=order).map(|i| out_text(&format!("e{i}"), law)).collect())),
            ("d", Val::One(out_text("d", law))),
            ("d0", Val::One(out_text("d0", law))),
            ("domain_ok", Val::One(domain)),
        ];
        let sig = "pub fn law(\n    in_x: State,\n    in_theta: Params,\n    in_known: Known,\n    in_rho: Gains,\n    \
                   in_r: Reference,\n) -> LawOutput {\n";
        fn_text(&doc_law, sig, &lets(5), &body, "LawOutput", &fields)
    });
    let plant_math = iface.plant_math.unwrap_or(math);
    let plant_text = body_text(&n, plant, plant_math).and_then(|body| {
        let mut l = lets(3);
        l.push(format!("    let {input_name} = in_u;"));
        let fields: Vec<(&str, Val)> = model
            .states
            .iter()
            .enumerate()
            .map(|(i, s)| (s.name.as_str(), Val::One(out_text(&format!("f{}", i + 1), plant))))
            .collect();
        let sig = "pub fn plant(in_x: State, in_theta: Params, in_known: Known, in_u: f64) -> State {\n";
        fn_text(&doc_plant, sig, &l, &body, "State", &fields)
    });
    let law_fn = match law_text {
        Some(t) => item_marker(t, &mut texts),
        None => {
            let law_body = body_or_marker(&n, law, math, &mut texts);
            let [d_x, d_th, d_k, d_g, d_r] = lets_tokens();
            let (p_x, p_th, p_k, p_g, p_r) = (ident(p_x), ident(p_th), ident(p_k), ident(p_g), ident(p_r));
            let alpha: Vec<TokenStream> = (1..=na).map(|i| out(&format!("alpha{i}"), law)).collect();
            let e: Vec<TokenStream> = (1..=order).map(|i| out(&format!("e{i}"), law)).collect();
            let (u, d, d0) = (out("u", law), out("d", law), out("d0", law));
            let domain = match &law.domain {
                Some(o) => operand(&n, law, o),
                None => quote!(true),
            };
            quote! {
                #[doc = #doc_law]
                #[inline]
                #[allow(non_snake_case, unused_variables, clippy::all)]
                pub fn law(#p_x: State, #p_th: Params, #p_k: Known, #p_g: Gains, #p_r: Reference) -> LawOutput {
                    #d_x
                    #d_th
                    #d_k
                    #d_g
                    #d_r
                    #law_body
                    LawOutput { u: #u, alpha: [#(#alpha),*], e: [#(#e),*], d: #d, d0: #d0, domain_ok: #domain }
                }
            }
        }
    };
    let plant_fn = match plant_text {
        Some(t) => item_marker(t, &mut texts),
        None => {
            let plant_body = body_or_marker(&n, plant, plant_math, &mut texts);
            let [d_x, d_th, d_k, _, _] = lets_tokens();
            let (p_x, p_th, p_k, input) = (ident(p_x), ident(p_th), ident(p_k), input());
            let f: Vec<TokenStream> = (1..=order).map(|i| out(&format!("f{i}"), plant)).collect();
            let state_fields = types[0].fields();
            quote! {
                #[doc = #doc_plant]
                #[inline]
                #[allow(non_snake_case, unused_variables, clippy::all)]
                pub fn plant(#p_x: State, #p_th: Params, #p_k: Known, in_u: f64) -> State {
                    #d_x
                    #d_th
                    #d_k
                    let #input = in_u;
                    #plant_body
                    State { #(#state_fields: #f),* }
                }
            }
        }
    };
    let doc_input = format!(
        " Name of the input{}.",
        if model.input.doc.is_empty() { String::new() } else { format!(": {}", model.input.doc) }
    );
    let out_names: Vec<String> = (1..=na)
        .map(|i| format!("alpha{i}"))
        .chain((1..=order).map(|i| format!("e{i}")))
        .chain(["u".to_string(), "D".to_string()])
        .collect();
    let nout = out_names.len();
    let ai: Vec<usize> = (0..na).collect();
    let ei: Vec<usize> = (0..order).collect();
    let ai_off: Vec<usize> = (0..na).collect();
    let ei_off: Vec<usize> = (na..na + order).collect();
    let (iu, id) = (na + order, na + order + 1);
    let ty_name = Ident::new(&iface.type_name, Span::call_site());
    let input_doc = model.input.doc.clone();
    let model_name = std::path::Path::new(source_label)
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| iface.type_name.clone());
    let doc_ty =
        format!(" The model `{model_name}` (`{source_label}`) as a type: generic code takes it as `M: Model`.");
    let derived =
        derived_items(&n, model, source_label, programs, iface, (traits.as_ref(), traits_text), &types, &mut texts);
    let derived_impls = |t: &TokenStream| {
        // Not linear in its estimates: no regressors function, the empty struct.
        let regressors = match programs.regression {
            Ok(_) => quote!(
                #[inline]
                fn regressors(x: State, k: Known, u: f64) -> Regressors {
                    regressors(x, k, u)
                }
                #[inline]
                fn signals(x: State, k: Known, u: f64) -> Signals {
                    signals(x, k, u)
                }
            ),
            Err(_) => quote!(
                fn regressors(_x: State, _k: Known, _u: f64) -> Regressors {
                    Regressors {}
                }
                fn signals(_x: State, _k: Known, _u: f64) -> Signals {
                    Signals {}
                }
            ),
        };
        quote! {
            type Regressors = Regressors;
            type Signals = Signals;
            type Jacobian = Jacobian;
            const BLOCKS: &'static [#t::RegressionBlock] = BLOCKS;
            const REGRESSION_ERROR: Option<&'static str> = REGRESSION_ERROR;
            const SOURCES: &'static [#t::RegressorSource] = SOURCES;
            const STATE_SIGNALS: &'static [usize] = STATE_SIGNALS;
            const SIGNAL_USES_INPUT: &'static [bool] = SIGNAL_USES_INPUT;
            #regressors
            #[inline]
            fn jacobian(x: State, th: Params, k: Known, u: f64) -> Jacobian { jacobian(x, th, k, u) }
            #[inline]
            fn lyapunov(x: State, th: Params, k: Known, g: Gains, r: Reference, u: f64) -> Lyapunov {
                lyapunov(x, th, k, g, r, u)
            }
        }
    };
    let trait_impls_text = traits_text.and_then(|t| {
        trait_impls_text(
            t,
            &iface.type_name,
            &model_name,
            source_label,
            (&input_name, &model.input.doc),
            na,
            order,
            programs.regression.is_ok(),
        )
    });
    let trait_impls = traits.as_ref().map(|t| match trait_impls_text {
        Some(text) => item_marker(text, &mut texts),
        None => {
            let derived_impls = derived_impls(t);
            quote! {
                impl #t::Vector for LawOutput {
                    const N: usize = #nout;
                    const NAMES: &'static [&'static str] = &LawOutput::NAMES;
                    const DOCS: &'static [&'static str] = &[""; #nout];
                    #[inline]
                    fn get(&self, i: usize) -> f64 {
                        match i {
                            #(#ai_off => self.alpha[#ai],)*
                            #(#ei_off => self.e[#ei],)*
                            #iu => self.u,
                            #id => self.d,
                            _ => f64::NAN,
                        }
                    }
                    #[inline]
                    fn set(&mut self, i: usize, v: f64) {
                        match i {
                            #(#ai_off => self.alpha[#ai] = v,)*
                            #(#ei_off => self.e[#ei] = v,)*
                            #iu => self.u = v,
                            #id => self.d = v,
                            _ => {}
                        }
                    }
                }
                impl #t::LawValues for LawOutput {
                    #[inline]
                    fn u(&self) -> f64 { self.u }
                    #[inline]
                    fn d(&self) -> f64 { self.d }
                    #[inline]
                    fn d0(&self) -> f64 { self.d0 }
                    #[inline]
                    fn domain_ok(&self) -> bool { self.domain_ok }
                    #[inline]
                    fn alpha(&self, i: usize) -> f64 { match self.alpha.get(i) { Some(v) => *v, None => f64::NAN } }
                    #[inline]
                    fn e(&self, i: usize) -> f64 { match self.e.get(i) { Some(v) => *v, None => f64::NAN } }
                }
                impl #t::Model for #ty_name {
                    const NAME: &'static str = #model_name;
                    const SOURCE: &'static str = #source_label;
                    const INPUT: &'static str = #input_name;
                    const INPUT_DOC: &'static str = #input_doc;
                    const ORDER: usize = #order;
                    type State = State;
                    type Params = Params;
                    type Known = Known;
                    type Gains = Gains;
                    type Reference = Reference;
                    type Output = LawOutput;
                    #[inline]
                    fn law(x: State, th: Params, k: Known, g: Gains, r: Reference) -> LawOutput { law(x, th, k, g, r) }
                    #[inline]
                    fn plant(x: State, th: Params, k: Known, u: f64) -> State { plant(x, th, k, u) }
                    #derived_impls
                }
            }
        }
    });

    let head = {
        let mut o = String::new();
        doc_line(&mut o, "", &doc_ty).map(|()| {
            let _ = writeln!(o, "#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]\npub struct {ty_name};");
            o
        })
    };
    let head = match head.filter(|t| lines_fit(t)) {
        Some(t) => item_marker(t, &mut texts),
        None => quote! {
            #[doc = #doc_ty]
            #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
            pub struct #ty_name;
        },
    };
    let law_output = law_output_text(&doc_input, &input_name, na, order, &out_names);
    let law_output = match law_output {
        Some(t) => item_marker(t, &mut texts),
        None => quote! {
            #[doc = #doc_input]
            pub const INPUT: &str = #input_name;

            /// What [`law`] returns; raw values (no checks beyond `domain_ok`).
            #[derive(Clone, Copy, Debug, Default, PartialEq)]
            pub struct LawOutput {
                /// The input that solves the last backstepping equation.
                pub u: f64,
                /// Virtual controls α1..α(n−1) (desired x2..xn).
                pub alpha: [f64; #na],
                /// Errors e1 = x1 − r0, e(i+1) = x(i+1) − αi.
                pub e: [f64; #order],
                /// Coefficient of u in the last equation; u = −c0/D, singular as D → 0.
                pub d: f64,
                /// ∂f_n/∂u, the input's gain in the model: the scale against which D is singular.
                pub d0: f64,
                /// Every sqrt argument was ≥ 0 and every ln argument > 0.
                pub domain_ok: bool,
            }

            impl LawOutput {
                /// Column names of the values: alpha1.., e1.., u, D.
                pub const NAMES: [&'static str; #nout] = [#(#out_names),*];
            }
        },
    };
    // The items moved into one stream (as `quote!` would splice them, without copying each).
    let tokens: TokenStream =
        [head].into_iter().chain(type_defs).chain([law_output, law_fn, plant_fn, derived]).chain(trait_impls).collect();
    let regressors = match &programs.regression {
        Ok(r) => stats_line("regressors", &r.program) + &stats_line("signals", &r.signal_program),
        Err(_) => "// regressors: none, the model is not linear in its estimates (REGRESSION_ERROR)\n".to_string(),
    };
    let code = match only_markers(tokens, &texts) {
        // Every item printed as text: nothing left for syn and prettyplease.
        Ok(code) => code,
        Err(tokens) => {
            let file: syn::File = match syn::parse2(tokens) {
                Ok(f) => f,
                // The tokens are built above from identifiers syn already accepted; failing here is a
                // generator bug, reported in the output so the build error points at it.
                Err(e) => {
                    return format!("compile_error!({:?});\n", format!("codegen produced unparsable code: {e}"));
                }
            };
            let mut code = prettyplease::unparse(&file);
            for (marker, text) in &texts {
                code = code.replacen(marker.as_str(), text, 1);
            }
            code
        }
    };
    format!(
        "// @generated by codegen from {source_label}. Do not edit: edit the model file and rebuild.\n\
         {}{regressors}{}{}\n{code}",
        stats_line("law", law),
        stats_line("jacobian", programs.jacobian),
        stats_line("lyapunov", programs.monitor),
    )
}

/// The items derived beyond the law: `Regressors`, `Block`, `BLOCKS`, `REGRESSION_ERROR`,
/// `regressors`, `Jacobian`, `jacobian`, `Lyapunov`, `lyapunov` (and, with traits, the
/// `Vector` impl of `Regressors` and the `JacobianValues` impl of `Jacobian`). `types` are
/// State, Params, Known, Gains, Reference; `texts` collects the bodies printed as text.
#[allow(clippy::too_many_arguments)] // one call site, every argument a different input
fn derived_items(
    n: &Names,
    model: &Model,
    source_label: &str,
    programs: &Programs,
    iface: &Interface,
    (traits, traits_text): (Option<&TokenStream>, Option<&str>),
    types: &[VecType],
    texts: &mut Vec<(String, String)>,
) -> TokenStream {
    let math = iface.math;
    let order = model.order();
    let input_name = &model.input.name;
    // Tokens only for the items not printed as text.
    let input = || Ident::new(input_name, Span::call_site());
    let lets_tokens = || destructure_tokens(types, ["in_x", "in_theta", "in_known", "in_rho", "in_r"]);
    let out = |name: &str, prog: &Program| -> TokenStream {
        prog.outputs.iter().find(|(k, _)| k == name).map(|(_, o)| value(n, prog, o)).unwrap_or_else(|| quote!(f64::NAN))
    };
    let state = |i: usize| model.states[i].name.as_str();
    let param = |j: usize| model.estimated[j].name.as_str();

    // Regression.
    let (reg_decls, reg_doc) = match &programs.regression {
        Ok(r) => (
            r.fields
                .iter()
                .map(|f| Decl {
                    name: f.name.clone(),
                    loc: Default::default(),
                    doc: match (f.param, f.output) {
                        (None, _) => {
                            format!("φ0 of `dot {}`: its right-hand side with every estimate at 0", state(f.equation))
                        }
                        (Some(j), Some(_)) => {
                            format!("φ of `{}` in `dot {}` (∂f/∂{})", param(j), state(f.equation), param(j))
                        }
                        (Some(j), None) => format!(
                            "φ of `{}` in `dot {}`: always 0, `{}` enters only other equations of the block",
                            param(j),
                            state(f.equation),
                            param(j)
                        ),
                    },
                })
                .collect::<Vec<Decl>>(),
            format!(
                " Regressors of `{source_label}`: each equation of a block is dx_i/dt = φ0_i + Σ θ_j·φ_ij, \
                 θ_j over the block's parameters. Block by block ([`BLOCKS`]), state by state: `phi0_<state>`, \
                 then `phi_<state>_<param>` for each parameter of the block (0 where it does not enter the \
                 equation). Equations in no block carry no estimate and have no regressor."
            ),
        ),
        Err(_) => {
            (Vec::new(), format!(" Empty: `{source_label}` is not linear in its estimates (see [`REGRESSION_ERROR`])."))
        }
    };
    let reg_type = VecType::new("Regressors", reg_doc, &reg_decls).item(traits, traits_text, texts);
    // Tokens built only for an item that is not printed as text (closures, as below).
    let blocks = || match &programs.regression {
        Ok(r) => r
            .blocks
            .iter()
            .map(|b| {
                let states: Vec<&str> = b.equations.iter().map(|&i| state(i)).collect();
                let params: Vec<&str> = b.params.iter().map(|&j| param(j)).collect();
                quote!(Block { states: &[#(#states),*], params: &[#(#params),*] })
            })
            .collect::<Vec<TokenStream>>(),
        Err(_) => Vec::new(),
    };
    let regression_error = || match &programs.regression {
        Ok(_) => quote!(None),
        Err(e) => quote!(Some(#e)),
    };
    let lets_text = |k: &[usize], params: &[&str]| -> Vec<String> {
        k.iter().zip(params).map(|(&i, p)| destructure_text(&types[i], p)).collect()
    };
    let input_let = format!("    let {input_name} = in_u;");
    let regressors_fn = programs.regression.as_ref().ok().map(|r| {
        let prog = &r.program;
        let doc = format!(
            " The regressors of `{source_label}` at (x, known, {input_name}): no estimate is read, so \
             dx/dt = φ0 + Σ θ·φ holds for any θ."
        );
        let text = body_text(n, prog, math).and_then(|body| {
            let mut l = lets_text(&[0, 2], &["in_x", "in_known"]);
            l.push(input_let.clone());
            let fields: Vec<(&str, Val)> = r
                .fields
                .iter()
                .map(|f| {
                    let v = match f.output {
                        Some(k) => value_text(n, prog, &prog.outputs[k].1),
                        None => "0.0".to_string(),
                    };
                    (f.name.as_str(), Val::One(v))
                })
                .collect();
            let sig = "pub fn regressors(in_x: State, in_known: Known, in_u: f64) -> Regressors {\n";
            fn_text(&doc, sig, &l, &body, "Regressors", &fields)
        });
        if let Some(t) = text {
            return item_marker(t, texts);
        }
        let body = body_or_marker(n, prog, math, texts);
        let fields: Vec<Ident> = r.fields.iter().map(|f| Ident::new(&f.name, Span::call_site())).collect();
        let vals: Vec<TokenStream> = r
            .fields
            .iter()
            .map(|f| match f.output {
                Some(k) => value(n, prog, &prog.outputs[k].1),
                None => quote!(0.0),
            })
            .collect();
        let ([d_x, _, d_k, _, _], input) = (lets_tokens(), input());
        quote! {
            #[doc = #doc]
            #[inline]
            #[allow(non_snake_case, unused_variables, clippy::all)]
            pub fn regressors(in_x: State, in_known: Known, in_u: f64) -> Regressors {
                #d_x
                #d_k
                let #input = in_u;
                #body
                Regressors { #(#fields: #vals),* }
            }
        }
    });
    // The distinct filtered signals and where each regressor value comes from.
    let sig_decls: Vec<Decl> = match &programs.regression {
        Ok(r) => r
            .signals
            .iter()
            .enumerate()
            .map(|(k, sg)| {
                let users: Vec<String> = r
                    .sources
                    .iter()
                    .zip(&r.fields)
                    .filter_map(|(src, f)| match *src {
                        Source::Signal { index, negated } if index == k => {
                            Some(format!("{}`{}`", if negated { "−" } else { "" }, f.name))
                        }
                        _ => None,
                    })
                    .collect();
                let state = r.state_signals.contains(&k).then_some("a block state (its filtered derivative is an output of the regression)");
                let parts: Vec<String> = state
                    .map(str::to_string)
                    .into_iter()
                    .chain((!users.is_empty()).then(|| format!("carries {}", users.join(", "))))
                    .chain(sg.uses_input.then(|| format!("depends on `{input_name}`")))
                    .collect();
                Decl { name: sg.name.clone(), loc: Default::default(), doc: parts.join("; ") }
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    let sig_type = VecType::new(
        "Signals",
        format!(
            " The distinct signals behind [`Regressors`] of `{source_label}`: each regressor value is a constant or \
             ± one of them ([`SOURCES`]) and each block state is one of them ([`STATE_SIGNALS`]), so an identifier \
             filters each once."
        ),
        &sig_decls,
    )
    .item(traits, traits_text, texts);
    let (sources, state_signals, uses_input): (&[Source], &[usize], Vec<bool>) = match &programs.regression {
        Ok(r) => (&r.sources, &r.state_signals, r.signals.iter().map(|s| s.uses_input).collect()),
        Err(_) => (&[], &[], Vec::new()),
    };
    let signals_fn = programs.regression.as_ref().ok().map(|r| {
        let prog = &r.signal_program;
        let doc =
            format!(" The distinct regressor signals of `{source_label}` at (x, known, {input_name}) ([`Signals`]).");
        let text = body_text(n, prog, math).and_then(|body| {
            let mut l = lets_text(&[0, 2], &["in_x", "in_known"]);
            l.push(input_let.clone());
            let fields: Vec<(&str, Val)> = r
                .signals
                .iter()
                .zip(&prog.outputs)
                .map(|(s, (_, o))| (s.name.as_str(), Val::One(value_text(n, prog, o))))
                .collect();
            let sig = "pub fn signals(in_x: State, in_known: Known, in_u: f64) -> Signals {\n";
            fn_text(&doc, sig, &l, &body, "Signals", &fields)
        });
        if let Some(t) = text {
            return item_marker(t, texts);
        }
        let body = body(n, prog, math);
        let fields: Vec<Ident> = r.signals.iter().map(|s| Ident::new(&s.name, Span::call_site())).collect();
        let vals: Vec<TokenStream> = prog.outputs.iter().map(|(_, o)| value(n, prog, o)).collect();
        let ([d_x, _, d_k, _, _], input) = (lets_tokens(), input());
        quote! {
            #[doc = #doc]
            #[inline]
            #[allow(non_snake_case, unused_variables, clippy::all)]
            pub fn signals(in_x: State, in_known: Known, in_u: f64) -> Signals {
                #d_x
                #d_k
                let #input = in_u;
                #body
                Signals { #(#fields: #vals),* }
            }
        }
    });
    let source_ty = || match traits {
        Some(t) => quote! {
            /// Where a regressor value comes from: a constant or ± a signal of [`Signals`].
            pub type Source = #t::RegressorSource;
        },
        None => quote! {
            /// Where a regressor value comes from: a constant or ± a signal of [`Signals`].
            #[derive(Clone, Copy, Debug, PartialEq)]
            pub enum Source {
                /// A constant (a unit-gain filter started at rest passes it unchanged).
                Constant(f64),
                /// Signal `index` of [`Signals`], negated or not.
                Signal { index: usize, negated: bool },
            }
        },
    };
    let doc_sources = format!(
        " For each value of [`Regressors`] (same order), where it comes from in `{source_label}`."
    );
    let doc_state_signals = " For each state of each block ([`BLOCKS`] order, then the block's states): its index in [`Signals`].";
    let doc_uses_input = format!(" For each field of [`Signals`]: it depends on the input `{input_name}`.");
    let srcs = (&doc_sources[..], sources);
    let (states, uses) = ((doc_state_signals, state_signals), (&doc_uses_input[..], &uses_input[..]));
    let consts = match traits_text.and_then(|t| signal_consts_text(t, srcs, states, uses)) {
        Some(text) => item_marker(text, texts),
        None => signal_consts_tokens(source_ty(), srcs, states, uses),
    };
    let signal_items: TokenStream = [sig_type, consts].into_iter().chain(signals_fn).collect();
    let block_and_lyapunov_ty = || match traits {
        Some(t) => (
            quote! {
                /// Equations coupled by shared parameters: one least-squares estimator for all of them.
                pub type Block = #t::RegressionBlock;
            },
            quote! {
                /// V = Σ eᵢ²/(2ρᵢ) and its derivative V̇ predicted along the model.
                pub type Lyapunov = #t::Lyapunov;
            },
        ),
        None => (
            quote! {
                /// Equations coupled by shared parameters: one least-squares estimator for all of them.
                #[derive(Clone, Copy, Debug, PartialEq, Eq)]
                pub struct Block {
                    /// The states whose equations the block holds, in chain order.
                    pub states: &'static [&'static str],
                    /// The estimated parameters that enter them, in declaration order.
                    pub params: &'static [&'static str],
                }
            },
            quote! {
                /// V = Σ eᵢ²/(2ρᵢ) and its derivative V̇ predicted along the model.
                #[derive(Clone, Copy, Debug, Default, PartialEq)]
                pub struct Lyapunov {
                    /// V = Σ eᵢ²/(2ρᵢ).
                    pub v: f64,
                    /// dV/dt along the model at the given input, the estimates held constant.
                    pub v_dot: f64,
                }
            },
        ),
    };
    let doc_blocks = format!(
        " The regression blocks of `{source_label}`, ordered by their first state: [`Regressors`] holds \
         them in this order."
    );
    let doc_error = match &programs.regression {
        Ok(_) => format!(" `None`: `{source_label}` is linear in its estimates (see [`regressors`])."),
        Err(_) => format!(
            " Why `{source_label}` has no regressors: it is not linear in an estimate. The law and the plant \
             do not need them; an identifier must refuse the model with this message."
        ),
    };

    // Jacobian.
    let jac = programs.jacobian;
    let jac_tokens = || {
        let rows: Vec<TokenStream> = (1..=order)
            .map(|i| {
                let row: Vec<TokenStream> = (1..=order).map(|j| out(&format!("dfdx_{i}_{j}"), jac)).collect();
                quote!([#(#row),*])
            })
            .collect();
        let dfdu: Vec<TokenStream> = (1..=order).map(|i| out(&format!("dfdu_{i}"), jac)).collect();
        (rows, dfdu)
    };
    let doc_jac = format!(
        " The Jacobians of `{source_label}`'s right-hand side f(x, θ, {input_name}), states in chain order \
         ([`State::NAMES`])."
    );
    let doc_dfdu = format!(" `dfdu[i]` = ∂f_i/∂{input_name} (0 but for the last equation).");
    let doc_jac_fn = format!(" ∂f/∂x and ∂f/∂{input_name} of [`plant`] at (x, θ, known, {input_name}).");
    let jac_impl = |t: &TokenStream| {
        quote! {
            impl #t::JacobianValues for Jacobian {
                #[inline]
                fn dfdx(&self, i: usize, j: usize) -> f64 {
                    match self.dfdx.get(i) { Some(row) => match row.get(j) { Some(v) => *v, None => f64::NAN }, None => f64::NAN }
                }
                #[inline]
                fn dfdu(&self, i: usize) -> f64 { match self.dfdu.get(i) { Some(v) => *v, None => f64::NAN } }
            }
        }
    };

    let out_text = |name: &str, prog: &Program| -> String {
        match prog.outputs.iter().find(|(k, _)| k == name) {
            Some((_, o)) => value_text(n, prog, o),
            None => "f64::NAN".to_string(),
        }
    };
    let jac_text = body_text(n, jac, math).and_then(|body| {
        let mut l = lets_text(&[0, 1, 2], &["in_x", "in_theta", "in_known"]);
        l.push(input_let.clone());
        let fields = [
            (
                "dfdx",
                Val::Matrix(
                    (1..=order)
                        .map(|i| (1..=order).map(|j| out_text(&format!("dfdx_{i}_{j}"), jac)).collect())
                        .collect(),
                ),
            ),
            ("dfdu", Val::Array((1..=order).map(|i| out_text(&format!("dfdu_{i}"), jac)).collect())),
        ];
        let sig = "pub fn jacobian(in_x: State, in_theta: Params, in_known: Known, in_u: f64) -> Jacobian {\n";
        fn_text(&doc_jac_fn, sig, &l, &body, "Jacobian", &fields)
    });
    let jac_fn = match jac_text {
        Some(t) => item_marker(t, texts),
        None => {
            let jac_body = body_or_marker(n, jac, math, texts);
            let ([d_x, d_th, d_k, _, _], input) = (lets_tokens(), input());
            let (rows, dfdu) = jac_tokens();
            quote! {
                #[doc = #doc_jac_fn]
                #[inline]
                #[allow(non_snake_case, unused_variables, clippy::all)]
                pub fn jacobian(in_x: State, in_theta: Params, in_known: Known, in_u: f64) -> Jacobian {
                    #d_x
                    #d_th
                    #d_k
                    let #input = in_u;
                    #jac_body
                    Jacobian { dfdx: [#(#rows),*], dfdu: [#(#dfdu),*] }
                }
            }
        }
    };

    // Lyapunov monitor.
    let mon = programs.monitor;
    let doc_mon = format!(
        " The Lyapunov monitor of `{source_label}`: V = Σ eᵢ²/(2ρᵢ) of the law's errors, and V̇ = Σ ∂V/∂xᵢ·fᵢ(x, θ, \
         {input_name}) + Σ ∂V/∂r_k·r_(k+1), the derivative the model predicts at the input `{input_name}` with \
         the estimates θ held constant. At the law's {input_name} and with exact estimates V̇ = −Σ eᵢ²; at any \
         other it differs by (eₙ/ρₙ)·D·({input_name} − law's {input_name})."
    );
    let mon_text = body_text(n, mon, math).and_then(|body| {
        let mut l = lets_text(&[0, 1, 2, 3, 4], &["in_x", "in_theta", "in_known", "in_rho", "in_r"]);
        l.push(input_let.clone());
        let fields = [("v", Val::One(out_text("v", mon))), ("v_dot", Val::One(out_text("v_dot", mon)))];
        let sig = "pub fn lyapunov(\n    in_x: State,\n    in_theta: Params,\n    in_known: Known,\n    in_rho: Gains,\n    \
                   in_r: Reference,\n    in_u: f64,\n) -> Lyapunov {\n";
        fn_text(&doc_mon, sig, &l, &body, "Lyapunov", &fields)
    });
    let mon_fn = match mon_text {
        Some(t) => item_marker(t, texts),
        None => {
            let mon_body = body_or_marker(n, mon, math, texts);
            let ([d_x, d_th, d_k, d_g, d_r], input) = (lets_tokens(), input());
            let (v, v_dot) = (out("v", mon), out("v_dot", mon));
            quote! {
                #[doc = #doc_mon]
                #[inline]
                #[allow(non_snake_case, unused_variables, clippy::all)]
                pub fn lyapunov(in_x: State, in_theta: Params, in_known: Known, in_rho: Gains, in_r: Reference, in_u: f64) -> Lyapunov {
                    #d_x
                    #d_th
                    #d_k
                    #d_g
                    #d_r
                    let #input = in_u;
                    #mon_body
                    Lyapunov { v: #v, v_dot: #v_dot }
                }
            }
        }
    };

    let block_lists: Vec<(Vec<String>, Vec<String>)> = match &programs.regression {
        Ok(r) => r
            .blocks
            .iter()
            .map(|b| {
                let lit = str_lit;
                (
                    b.equations.iter().map(|&i| lit(state(i))).collect(),
                    b.params.iter().map(|&j| lit(param(j))).collect(),
                )
            })
            .collect(),
        Err(_) => Vec::new(),
    };
    let consts = traits_text.and_then(|t| {
        regression_consts_text(t, &doc_blocks, &block_lists, &doc_error, programs.regression.as_ref().err())
    });
    let consts = match consts {
        Some(text) => item_marker(text, texts),
        None => {
            let (block_ty, blocks, regression_error) = (block_and_lyapunov_ty().0, blocks(), regression_error());
            quote! {
                #block_ty

                #[doc = #doc_blocks]
                pub const BLOCKS: &[Block] = &[#(#blocks),*];

                #[doc = #doc_error]
                pub const REGRESSION_ERROR: Option<&str> = #regression_error;
            }
        }
    };
    let jac_ty = traits_text.and_then(|t| jacobian_ty_text(t, &doc_jac, &doc_dfdu, order));
    let jac_ty = match jac_ty {
        Some(text) => item_marker(text, texts),
        None => {
            let jac_impl = traits.map(jac_impl);
            quote! {
                #[doc = #doc_jac]
                #[derive(Clone, Copy, Debug, Default, PartialEq)]
                pub struct Jacobian {
                    /// `dfdx[i][j]` = ∂f_i/∂x_j (row i: equation i, in chain order).
                    pub dfdx: [[f64; #order]; #order],
                    #[doc = #doc_dfdu]
                    pub dfdu: [f64; #order],
                }

                #jac_impl
            }
        }
    };
    let lyapunov_ty = match traits_text {
        Some(t) => item_marker(
            format!(
                "/// V = Σ eᵢ²/(2ρᵢ) and its derivative V̇ predicted along the model.\npub type Lyapunov = {t}::Lyapunov;\n"
            ),
            texts,
        ),
        None => block_and_lyapunov_ty().1,
    };
    // Moved into one stream, as `quote!` would splice them (see `emit`).
    [reg_type, consts]
        .into_iter()
        .chain(regressors_fn)
        .chain([signal_items, jac_ty, jac_fn, lyapunov_ty, mon_fn])
        .collect()
}

/// Function names usable in model files, for documentation and error messages.
pub fn model_functions() -> Vec<&'static str> {
    let mut v: Vec<&str> = Func::ALL.iter().filter(|f| **f != Func::Sech2).map(|f| f.table().name).collect();
    v.push("powi");
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unparse(tokens: TokenStream) -> String {
        prettyplease::unparse(&syn::parse2::<syn::File>(tokens).expect("tokens parse"))
    }

    /// The literals printed without proc-macro2 are its own, byte for byte.
    #[test]
    fn literal_text_is_proc_macro2s() {
        let strs = "|x1|θ̂ρ|a \"q\" b|back\\slash|it's|\0|\01|\08|\0x|tab\there|new\nline|\u{7f}\u{80}\u{200b}\u{feff}|e\u{301}|\r\n\x1b";
        for s in strs.split('|') {
            assert_eq!(str_lit(s), Literal::string(s).to_string(), "{s:?}");
        }
        // Every printable ASCII character on the per-character path (its quote and backslash
        // keep it off the whole-string one).
        let ascii: String = (' '..='~').collect();
        assert_eq!(str_lit(&ascii), Literal::string(&ascii).to_string());
        // And every other character taken as it is: each its own escape.
        let own: String = ('\u{80}'..'\u{2300}').filter(|&c| is_own_escape(c)).collect();
        for ch in own.chars() {
            assert!(ch.escape_debug().eq([ch]), "{ch:?}");
        }
        assert_eq!(str_lit(&own), Literal::string(&own).to_string());
        let nums = [0.0, 0.5, 1.0, 2.0, 4.0, 0.1, 1e-7, 1.5e-300, 123456789.0, 1e16, 1e21, f64::MAX, f64::MIN_POSITIVE];
        for c in nums {
            let mut out = String::new();
            push_f64(&mut out, c);
            assert_eq!(out, Literal::f64_unsuffixed(c).to_string(), "{c:e}");
        }
    }

    /// `long_lines` gives every line of `str::lines` longer than `TEXT_LINE_MAX`, whatever the
    /// line endings and the lengths around the window it skips.
    #[test]
    fn long_lines_are_the_long_lines() {
        let line = |n: usize, c: char| std::iter::repeat_n(c, n).collect::<String>();
        let mut texts = Vec::new();
        for a in [0, 1, 40, 79, 80, 81, 82, 200] {
            for b in [0, 1, 40, 80, 81] {
                for end in ["", "\n", "\r\n", "\r"] {
                    texts.push(format!("{}\n{}\r\n{}{end}", line(a, 'x'), line(b, 'θ'), line(a + b, 'y')));
                    texts.push(format!("{}{end}\n\n{}\r{end}", line(b, 'z'), line(a, 'w')));
                }
            }
        }
        for t in &texts {
            let want: Vec<&str> = t.lines().filter(|l| l.len() > TEXT_LINE_MAX).collect();
            let got: Vec<&str> = long_lines(t).filter(|l| l.len() > TEXT_LINE_MAX).collect();
            assert_eq!(got, want, "{t:?}");
        }
    }

    /// Names and docs of every length around the margins of prettyplease's one-line arrays
    /// and struct literals: where the text printer answers, it is prettyplease's output byte
    /// for byte, and it answers for all but the few cases too close to a limit to be sure.
    #[test]
    fn vec_type_text_is_prettyplease_formatting() {
        let docs = [
            String::new(),
            "short".to_string(),
            "θ̂ with `code`, \"quotes\", a \\ backslash and trailing spaces   ".to_string(),
            "a long doc comment that goes well past the margin of eighty-nine columns, as model docs may do"
                .to_string(),
        ];
        let traits_tokens = quote!(crate::model);
        let (mut answered, mut total) = (0, 0);
        for n in 0..=5usize {
            for len in 1..=70usize {
                for (di, doc) in docs.iter().enumerate() {
                    let decls: Vec<Decl> = (0..n)
                        .map(|i| Decl {
                            name: format!("{}{i}", "x".repeat(len)),
                            loc: Default::default(),
                            doc: docs[(di + i) % docs.len()].clone(),
                        })
                        .collect();
                    let ty_name = if len % 2 == 0 { "State" } else { "Regressors" };
                    let t = VecType::new(ty_name, format!(" {doc}"), &decls);
                    for traits in [None, Some("crate::model")] {
                        // Past 40 bytes, lines of the Vector impl pass the text limit.
                        total += usize::from(len <= 40);
                        let Some(text) = t.text(traits) else { continue };
                        answered += usize::from(len <= 40);
                        let expected = unparse(t.tokens(traits.map(|_| &traits_tokens)));
                        if text != expected {
                            let line = text.lines().zip(expected.lines()).position(|(a, b)| a != b).unwrap_or(0);
                            panic!(
                                "n {n}, name length {len}, doc {di}, traits {traits:?}, line {}:\n  text:         {:?}\n  prettyplease: {:?}",
                                line + 1,
                                text.lines().nth(line),
                                expected.lines().nth(line)
                            );
                        }
                    }
                }
            }
        }
        assert!(answered * 10 >= total * 9, "the text printer answered only {answered} of {total}");
    }

    /// As `vec_type_text_is_prettyplease_formatting`, for the regressor sources and the
    /// signal tables: every count and literal width around the margin.
    #[test]
    fn signal_consts_text_is_prettyplease_formatting() {
        let source_ty = quote! {
            /// Where a regressor value comes from: a constant or ± a signal of [`Signals`].
            pub type Source = crate::model::RegressorSource;
        };
        let consts = [0.0, -1.0, 2.5, -0.0, 1e-7, 123456.789, -0.125];
        let (mut answered, mut total) = (0, 0);
        for n in 0..=8usize {
            for shift in 0..consts.len() {
                for signal_every in [0usize, 1, 2, 3] {
                    let sources: Vec<Source> = (0..n)
                        .map(|i| match signal_every {
                            k if k > 0 && i % k == 0 => Source::Signal { index: i * 37 % 13, negated: i % 3 == 1 },
                            _ => Source::Constant(consts[(i + shift) % consts.len()]),
                        })
                        .collect();
                    // Tables up to the margin (past it prettyplease fills them: the token path).
                    let states: Vec<usize> = (0..(n + shift) % 6).map(|i| i * 7 % 11).collect();
                    let uses: Vec<bool> = (0..(n + 2 * shift) % 7).map(|i| i % 4 == 1).collect();
                    let doc = " a doc";
                    total += 1;
                    let Some(text) = signal_consts_text("crate::model", (doc, &sources), (doc, &states), (doc, &uses))
                    else {
                        continue;
                    };
                    answered += 1;
                    let expected =
                        unparse(signal_consts_tokens(source_ty.clone(), (doc, &sources), (doc, &states), (doc, &uses)));
                    assert_eq!(text, expected, "n {n}, shift {shift}, signal every {signal_every}");
                }
            }
        }
        assert!(answered * 4 >= total * 3, "the text printer answered only {answered} of {total}");
    }

    #[test]
    fn docs_prettyplease_prints_otherwise_take_the_token_path() {
        for doc in ["/ a leading slash", "two\nlines", "a\ttab"] {
            let t = VecType::new("State", format!(" {doc}"), &[]);
            let decls = [Decl { name: "x1".into(), loc: Default::default(), doc: doc.to_string() }];
            let d = VecType::new("State", " fine".into(), &decls);
            assert!(d.text(None).is_none() || doc.starts_with('/'), "{doc:?}");
            if doc.starts_with('/') {
                // ` / …`: the leading space keeps it a `///` line.
                assert_eq!(t.text(None).unwrap(), unparse(t.tokens(None)));
            } else {
                assert!(t.text(None).is_none(), "{doc:?}");
            }
        }
    }
}
