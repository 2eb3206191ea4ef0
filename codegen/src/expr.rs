//! The expression arena: hash-consed nodes, simplifying smart constructors, exact
//! differentiation and a numeric interpreter.
//!
//! Nodes live in one `Vec` (the children of all sums and products in one list beside it);
//! children always have smaller [`Id`]s than their parents, so a forward pass over the arena
//! evaluates everything in dependency order. Constants are stored as canonical `f64` bits so that
//! `Node: Eq + Hash` and equal expressions share one id.
//!
//! Canonical forms, enforced by the constructors (never build a `Node` by hand):
//! - `Sum` has ≥ 2 terms, flattened, sorted by id, like terms collected (`2·t + 3·t → 5·t`), at most
//!   one constant term;
//! - `Prod` has ≥ 2 factors, flattened, sorted by id, like bases collected into integer powers
//!   (`t·t⁻¹ → 1`, `t·t → t²`), at most one constant factor, which comes first; no factor is a
//!   sum whose terms are all negative (its sign goes to the constant), and a reciprocal b⁻ᵏ never
//!   meets a sum whose every term carries bᵏ (the sum is divided through);
//! - `Pow` has an integer exponent ∉ {0, 1} and a base that is neither a constant nor a product;
//! - `Call` applies one [`Func`]; constant arguments are folded.
//!
//! This module knows nothing about models, backstepping or Rust tokens.

use std::fmt;

/// Index of a node in the [`Arena`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Id(pub u32);

impl Id {
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// Unary functions of the model language. [`Func::table`] is the one place that knows how each is
/// written in a model file, evaluated, differentiated and printed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Func {
    Sqrt,
    Exp,
    Ln,
    Sin,
    Cos,
    Tanh,
    /// sech²(z) = 1/cosh²(z), the derivative of tanh. A node of its own because 1 − tanh²(z)
    /// cancels catastrophically once tanh has rounded to ±1 (|z| ≳ 19).
    Sech2,
}

/// How a function is evaluated and printed, and whether it counts as transcendental.
pub struct FuncInfo {
    /// Name in model files and in emitted code (as a method: `z.sqrt()`).
    pub name: &'static str,
    /// The `libm` function that computes it (for `no_std` code; `None`: lowered before emission).
    pub libm: Option<&'static str>,
    pub eval: fn(f64) -> f64,
    pub transcendental: bool,
}

fn sech2(z: f64) -> f64 {
    let c = z.cosh();
    1.0 / (c * c)
}

impl Func {
    pub const ALL: [Func; 7] = [Func::Sqrt, Func::Exp, Func::Ln, Func::Sin, Func::Cos, Func::Tanh, Func::Sech2];

    pub fn table(self) -> FuncInfo {
        match self {
            Func::Sqrt => FuncInfo { name: "sqrt", libm: Some("sqrt"), eval: f64::sqrt, transcendental: false },
            Func::Exp => FuncInfo { name: "exp", libm: Some("exp"), eval: f64::exp, transcendental: true },
            Func::Ln => FuncInfo { name: "ln", libm: Some("log"), eval: f64::ln, transcendental: true },
            Func::Sin => FuncInfo { name: "sin", libm: Some("sin"), eval: f64::sin, transcendental: true },
            Func::Cos => FuncInfo { name: "cos", libm: Some("cos"), eval: f64::cos, transcendental: true },
            Func::Tanh => FuncInfo { name: "tanh", libm: Some("tanh"), eval: f64::tanh, transcendental: true },
            Func::Sech2 => FuncInfo { name: "sech2", libm: None, eval: sech2, transcendental: true },
        }
    }

    /// Functions a model file may call by name (`sech2` is internal but harmless to expose).
    pub fn from_name(name: &str) -> Option<Func> {
        Func::ALL.into_iter().find(|f| f.table().name == name)
    }

    /// d f(z)/dz expressed in the arena, given the node `call = f(z)` and its argument `z`.
    fn derivative(self, ar: &mut Arena, call: Id, z: Id) -> Id {
        match self {
            // d sqrt(z) = 1/(2 sqrt(z)): reuses the sqrt node.
            Func::Sqrt => {
                let inv = ar.pow(call, -1);
                let half = ar.num(0.5);
                ar.mul(&[half, inv])
            }
            Func::Exp => call,
            Func::Ln => ar.pow(z, -1),
            Func::Sin => ar.call(Func::Cos, z),
            Func::Cos => {
                let s = ar.call(Func::Sin, z);
                ar.neg(s)
            }
            Func::Tanh => ar.call(Func::Sech2, z),
            // d sech²(z) = −2 sech²(z) tanh(z): closed over {tanh, sech2}.
            Func::Sech2 => {
                let t = ar.call(Func::Tanh, z);
                let m2 = ar.num(-2.0);
                ar.mul(&[m2, call, t])
            }
        }
    }
}

/// One node of the arena, as [`Arena::node`] gives it: a sum's terms and a product's factors
/// borrowed from the arena's one list of children.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Node<'a> {
    /// A constant, as canonical `f64` bits (never NaN, never −0).
    Const(u64),
    /// A symbol: index into [`Arena::symbols`].
    Sym(u32),
    Sum(&'a [Id]),
    Prod(&'a [Id]),
    Pow(Id, i32),
    Call(Func, Id),
}

impl Node<'_> {
    /// The node with a sum's or product's children left out (empty): its kind and scalar
    /// fields, no longer borrowing the arena.
    pub fn without_children(self) -> Node<'static> {
        match self {
            Node::Const(b) => Node::Const(b),
            Node::Sym(k) => Node::Sym(k),
            Node::Sum(_) => Node::Sum(&[]),
            Node::Prod(_) => Node::Prod(&[]),
            Node::Pow(b, k) => Node::Pow(b, k),
            Node::Call(f, z) => Node::Call(f, z),
        }
    }
}

/// A node as the arena stores it: a sum's or product's children are the range `start..end` of
/// the arena's `children` (no list allocated per node).
#[derive(Clone, Copy, Debug)]
enum Stored {
    Const(u64),
    Sym(u32),
    Sum(u32, u32),
    Prod(u32, u32),
    Pow(Id, i32),
    Call(Func, Id),
}

/// A node's kind and scalar fields (see [`Arena::shape`]).
#[derive(Clone, Copy)]
enum Shape {
    Leaf,
    Sum,
    Prod,
    Pow(Id, i32),
    Call(Func, Id),
}

// Ids, nodes and names hash fast and need no protection from adversarial keys: FxHash, not
// SipHash.

/// The hash of a symbol's name.
fn name_hash(name: &str) -> u64 {
    use std::hash::BuildHasher;
    rustc_hash::FxBuildHasher.hash_one(name)
}

/// The hash of a node (its kind and fields; a sum's or product's children by value).
fn node_hash(node: Node<'_>) -> u64 {
    use std::hash::BuildHasher;
    rustc_hash::FxBuildHasher.hash_one(node)
}

/// Where a partial function of a model is defined: `sqrt(z)` needs z ≥ 0, `ln(z)` z > 0, a
/// divisor z ≠ 0. The model's parser records one for each it lowers, beside the value, because
/// the simplifying constructors may drop the function itself (`powi(sqrt(z), 2)` → z,
/// `sqrt(z)·sqrt(z)` → z, `z/z` → 1): the condition must still be checked where the model, as
/// written, is undefined.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Guard {
    NonNeg(Id),
    Pos(Id),
    NonZero(Id),
}

impl Guard {
    /// The expression the condition is on.
    pub fn arg(self) -> Id {
        match self {
            Guard::NonNeg(z) | Guard::Pos(z) | Guard::NonZero(z) => z,
        }
    }

    /// Whether the condition holds for the value `z` of [`Guard::arg`] (false for NaN).
    pub fn holds(self, z: f64) -> bool {
        match self {
            Guard::NonNeg(_) => z >= 0.0,
            Guard::Pos(_) => z > 0.0,
            Guard::NonZero(_) => z.abs() > 0.0,
        }
    }

    /// The condition a node itself imposes whenever it is computed, if any: that of a sqrt or
    /// ln call (the emitted code checks those of every call it computes).
    pub fn of_node(ar: &Arena, id: Id) -> Option<Guard> {
        match ar.node(id) {
            Node::Call(Func::Sqrt, z) => Some(Guard::NonNeg(z)),
            Node::Call(Func::Ln, z) => Some(Guard::Pos(z)),
            _ => None,
        }
    }
}

/// Why an expression could not be built.
#[derive(Clone, Debug, PartialEq)]
pub enum ExprError {
    /// Constant folding produced NaN or ±∞ (e.g. `1/0`, `sqrt(-1)`).
    NonFiniteConstant(String),
    /// Nested integer powers whose exponents multiply beyond ±2³¹ (`powi(powi(x, 65536), 65536)`).
    ExponentOverflow { outer: i32, inner: i32 },
}

impl fmt::Display for ExprError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExprError::NonFiniteConstant(what) => {
                write!(f, "constant expression {what} is not a finite number")
            }
            ExprError::ExponentOverflow { outer, inner } => {
                write!(f, "the exponents {inner} and {outer} multiply beyond the range of powi (±2147483647)")
            }
        }
    }
}

/// The hash-consed arena. Symbols are registered by name; nodes are created only through the
/// smart constructors, which keep the canonical forms described in the module docs.
#[derive(Clone, Debug, Default)]
pub struct Arena {
    /// The nodes in creation order (an `Id` is the position).
    nodes: Vec<Stored>,
    /// The children of every sum and product, one list after another (see [`Stored`]).
    children: Vec<Id>,
    /// Hash-consing: (hash, id) of every node, looked up by the node's contents (see
    /// [`node_hash`]) so that a node that already exists is found from a slice of children.
    table: hashbrown::HashTable<(u64, u32)>,
    symbols: Vec<String>,
    /// (hash of the name, index into `symbols`) of every symbol, looked up by name (a model may
    /// have thousands of `let` names): the names are stored once, in `symbols`.
    symbol_table: hashbrown::HashTable<(u64, u32)>,
    /// First constant-folding failure, reported by the caller (constructors cannot fail).
    error: Option<ExprError>,
    /// Children stored over all nodes (see [`Arena::size`]).
    edges: usize,
    /// c·t → t for the products with a constant c that [`Arena::split_coef`] has split.
    /// By id, [`UNSET`] where not split.
    coef_free: Vec<Id>,
    /// Cleared working lists and maps of the constructors, reused instead of allocated per call
    /// (the constructors recurse, so each takes its own from the pool and gives it back).
    lists: Vec<Vec<Id>>,
    maps: Vec<SmallMap<f64>>,
    exps: Vec<SmallMap<i32>>,
    /// (base, power) lists of [`Arena::common_factors`].
    factor_lists: Vec<Vec<(Id, i32)>>,
    /// The ids of the constants 0, 1 and −1 once interned (see `small_consts_set`): the
    /// constructors ask for them all the time.
    small_consts: [u32; 3],
    /// Which of `small_consts` are set (bit k for slot k).
    small_consts_set: u8,
    /// The memos of [`Arena::directional`] and [`Arena::substitute`], which run thousands of
    /// times per model: reused, not allocated each call.
    memos: Vec<Memo>,
    /// Working storage a pass over the arena leaves for the next one (the scheduler's, sized by
    /// the arena: a model is scheduled several times). Not cloned.
    pub(crate) scratch: Scratch,
}

/// A slot for one value of any type (see [`Arena::scratch`]): a clone is empty.
#[derive(Default)]
pub(crate) struct Scratch(Option<Box<dyn std::any::Any + Send + Sync>>);

impl Scratch {
    /// The value left, if it is a `T`.
    pub(crate) fn take<T: 'static>(&mut self) -> Option<T> {
        self.0.take().and_then(|b| b.downcast().ok()).map(|b| *b)
    }

    pub(crate) fn put<T: std::any::Any + Send + Sync>(&mut self, v: T) {
        self.0 = Some(Box::new(v));
    }
}

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Scratch(None)
    }
}

impl fmt::Debug for Scratch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Scratch")
    }
}

/// Per-node results of one recursive pass, stored densely by id: a lookup is an index, not a
/// hash, and only the entries set are reset afterwards.
#[derive(Clone, Debug, Default)]
struct Memo {
    slots: Vec<Id>,
    set: Vec<Id>,
}

/// An empty [`Memo`] slot (no node has this id).
const UNSET: Id = Id(u32::MAX);

impl Memo {
    fn get(&self, e: Id) -> Option<Id> {
        self.slots.get(e.index()).copied().filter(|&d| d != UNSET)
    }

    fn insert(&mut self, e: Id, d: Id) {
        if self.slots.len() <= e.index() {
            self.slots.resize(e.index() + 1, UNSET);
        }
        if self.slots[e.index()] == UNSET {
            self.set.push(e);
        }
        self.slots[e.index()] = d;
    }

    fn clear(&mut self) {
        for e in self.set.drain(..) {
            self.slots[e.index()] = UNSET;
        }
    }
}

/// An insertion-ordered map from ids, as `IndexMap` iterates and drains, for the constructors'
/// working maps: most products and sums have a few factors or terms, found by a linear scan
/// without hashing; past [`SmallMap::LINEAR`] entries a hash index takes over.
#[derive(Clone, Debug)]
struct SmallMap<V> {
    entries: Vec<(Id, V)>,
    /// Key → position in `entries`, kept only past `LINEAR` entries.
    index: rustc_hash::FxHashMap<Id, usize>,
}

impl<V> Default for SmallMap<V> {
    fn default() -> Self {
        SmallMap { entries: Vec::new(), index: Default::default() }
    }
}

impl<V: Copy + Default + std::ops::AddAssign> SmallMap<V> {
    const LINEAR: usize = 16;

    fn position(&self, key: Id) -> Option<usize> {
        if self.entries.len() <= Self::LINEAR {
            self.entries.iter().position(|e| e.0 == key)
        } else {
            self.index.get(&key).copied()
        }
    }

    /// `*map.entry(key).or_insert(V::default()) += v`.
    fn add(&mut self, key: Id, v: V) {
        match self.position(key) {
            Some(i) => self.entries[i].1 += v,
            None => {
                self.entries.push((key, V::default()));
                let n = self.entries.len();
                if n == Self::LINEAR + 1 {
                    self.index.extend(self.entries.iter().enumerate().map(|(i, e)| (e.0, i)));
                } else if n > Self::LINEAR + 1 {
                    self.index.insert(key, n - 1);
                }
                self.entries[n - 1].1 += v;
            }
        }
    }

    fn get(&self, key: Id) -> Option<V> {
        self.position(key).map(|i| self.entries[i].1)
    }

    fn clear(&mut self) {
        self.entries.clear();
        self.index.clear();
    }
}

fn canon_bits(v: f64) -> u64 {
    if v == 0.0 { 0 } else { v.to_bits() }
}

impl Arena {
    /// An empty arena with room for a small model's nodes and symbols (`Arena::default()`
    /// allocates nothing): the node and symbol tables then skip their first few doublings.
    pub fn new() -> Self {
        let mut ar = Self::default();
        ar.nodes.reserve(Self::INITIAL_NODES);
        ar.children.reserve(2 * Self::INITIAL_NODES);
        ar.table.reserve(Self::INITIAL_NODES, |&(h, _)| h);
        ar.symbols.reserve(Self::INITIAL_SYMBOLS);
        ar.symbol_table.reserve(Self::INITIAL_SYMBOLS, |&(h, _)| h);
        ar
    }

    const INITIAL_NODES: usize = 128;
    const INITIAL_SYMBOLS: usize = 32;

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Nodes plus the children they store: the memory and the time a pass over the arena
    /// takes (a sum of k terms weighs k + 1).
    pub fn size(&self) -> usize {
        self.nodes.len() + self.edges
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    #[inline]
    pub fn node(&self, id: Id) -> Node<'_> {
        self.view(self.nodes[id.index()])
    }

    /// The children of a node: a sum's terms, a product's factors, the base of a power, the
    /// argument of a call; none for a constant or a symbol.
    #[inline]
    pub fn operands(&self, id: Id) -> &[Id] {
        match &self.nodes[id.index()] {
            Stored::Sum(a, b) | Stored::Prod(a, b) => &self.children[*a as usize..*b as usize],
            Stored::Pow(b, _) | Stored::Call(_, b) => std::slice::from_ref(b),
            Stored::Const(_) | Stored::Sym(_) => &[],
        }
    }

    #[inline]
    fn view(&self, s: Stored) -> Node<'_> {
        match s {
            Stored::Const(b) => Node::Const(b),
            Stored::Sym(k) => Node::Sym(k),
            Stored::Sum(a, b) => Node::Sum(&self.children[a as usize..b as usize]),
            Stored::Prod(a, b) => Node::Prod(&self.children[a as usize..b as usize]),
            Stored::Pow(b, k) => Node::Pow(b, k),
            Stored::Call(f, z) => Node::Call(f, z),
        }
    }

    pub fn symbols(&self) -> &[String] {
        &self.symbols
    }

    /// Takes the first constant-folding error, if any happened since the last call.
    pub fn take_error(&mut self) -> Option<ExprError> {
        self.error.take()
    }

    /// The id of `node`, added if new (a sum's or product's children copied into the arena's
    /// list only then: most constructions find an existing node).
    fn intern(&mut self, node: Node<'_>) -> Id {
        let hash = node_hash(node);
        if let Some(&(_, i)) = self.table.find(hash, |&(h, i)| h == hash && self.node(Id(i)) == node) {
            return Id(i);
        }
        let i = self.nodes.len() as u32;
        let mut list = |xs: &[Id]| {
            let a = self.children.len() as u32;
            self.children.extend_from_slice(xs);
            (a, self.children.len() as u32)
        };
        let stored = match node {
            Node::Const(b) => Stored::Const(b),
            Node::Sym(k) => Stored::Sym(k),
            Node::Sum(xs) => {
                let (a, b) = list(xs);
                Stored::Sum(a, b)
            }
            Node::Prod(xs) => {
                let (a, b) = list(xs);
                Stored::Prod(a, b)
            }
            Node::Pow(b, k) => Stored::Pow(b, k),
            Node::Call(f, z) => Stored::Call(f, z),
        };
        self.edges += match node {
            Node::Sum(xs) | Node::Prod(xs) => xs.len(),
            Node::Pow(..) | Node::Call(..) => 1,
            Node::Const(_) | Node::Sym(_) => 0,
        };
        self.nodes.push(stored);
        self.table.insert_unique(hash, (hash, i), |&(h, _)| h);
        Id(i)
    }

    /// The sum (`sum`) or product of canonical, sorted `xs`.
    fn intern_list(&mut self, sum: bool, xs: &[Id]) -> Id {
        self.intern(if sum { Node::Sum(xs) } else { Node::Prod(xs) })
    }

    /// What a recursive pass needs to know of a node without cloning its children.
    fn shape(&self, id: Id) -> Shape {
        match self.nodes[id.index()] {
            Stored::Const(_) | Stored::Sym(_) => Shape::Leaf,
            Stored::Sum(..) => Shape::Sum,
            Stored::Prod(..) => Shape::Prod,
            Stored::Pow(b, k) => Shape::Pow(b, k),
            Stored::Call(f, z) => Shape::Call(f, z),
        }
    }

    fn take_list(&mut self) -> Vec<Id> {
        self.lists.pop().unwrap_or_default()
    }

    fn give_list(&mut self, mut v: Vec<Id>) {
        v.clear();
        self.lists.push(v);
    }

    /// The children of a sum or product into a pooled list (empty for other nodes), so that a
    /// recursive pass can construct while it walks them without cloning the node.
    fn children_list(&mut self, id: Id) -> Vec<Id> {
        let mut v = self.take_list();
        if let Node::Sum(xs) | Node::Prod(xs) = self.node(id) {
            v.extend_from_slice(xs);
        }
        v
    }

    /// The symbol named `name`, registered on first use.
    pub fn sym(&mut self, name: &str) -> Id {
        let hash = name_hash(name);
        let k = match self.symbol_index_hashed(name, hash) {
            Some(k) => k as u32,
            None => {
                let k = self.symbols.len() as u32;
                self.symbols.push(name.to_string());
                self.symbol_table.insert_unique(hash, (hash, k), |&(h, _)| h);
                k
            }
        };
        self.intern(Node::Sym(k))
    }

    /// Index of a registered symbol.
    pub fn symbol_index(&self, name: &str) -> Option<usize> {
        self.symbol_index_hashed(name, name_hash(name))
    }

    fn symbol_index_hashed(&self, name: &str, hash: u64) -> Option<usize> {
        let found = self.symbol_table.find(hash, |&(h, k)| h == hash && self.symbols[k as usize] == name);
        found.map(|&(_, k)| k as usize)
    }

    pub fn num(&mut self, v: f64) -> Id {
        let v = if v.is_finite() {
            v
        } else {
            if self.error.is_none() {
                self.error = Some(ExprError::NonFiniteConstant(format!("{v}")));
            }
            0.0
        };
        // −0 is 0 (`canon_bits`), and so is its slot.
        let slot = if v == 0.0 {
            0
        } else if v == 1.0 {
            1
        } else if v == -1.0 {
            2
        } else {
            return self.intern(Node::Const(canon_bits(v)));
        };
        if self.small_consts_set & (1 << slot) != 0 {
            return Id(self.small_consts[slot]);
        }
        let id = self.intern(Node::Const(canon_bits(v)));
        self.small_consts[slot] = id.0;
        self.small_consts_set |= 1 << slot;
        id
    }

    #[inline]
    pub fn as_const(&self, id: Id) -> Option<f64> {
        match self.nodes[id.index()] {
            Stored::Const(b) => Some(f64::from_bits(b)),
            _ => None,
        }
    }

    pub fn is_zero(&self, id: Id) -> bool {
        self.as_const(id) == Some(0.0)
    }

    /// Splits a term into (constant coefficient, rest); rest is `None` for a pure constant.
    pub fn split_coef(&mut self, id: Id) -> (f64, Option<Id>) {
        // By reference: sums are split very often (every term of every `add`) and need no copy.
        let c = match self.nodes[id.index()] {
            Stored::Const(b) => return (f64::from_bits(b), None),
            Stored::Prod(a, _) => match self.as_const(self.children[a as usize]) {
                Some(c) => c,
                None => return (1.0, Some(id)),
            },
            _ => return (1.0, Some(id)),
        };
        if let Some(&rest) = self.coef_free.get(id.index())
            && rest != UNSET
        {
            return (c, Some(rest));
        }
        let mut fs = self.children_list(id);
        fs.remove(0);
        let rest = self.prod_of(&mut fs);
        self.give_list(fs);
        if self.coef_free.len() <= id.index() {
            self.coef_free.resize(id.index() + 1, UNSET);
        }
        self.coef_free[id.index()] = rest;
        (c, Some(rest))
    }

    /// The numeric coefficient of a term (the constant itself for a constant).
    fn coef_of(&self, id: Id) -> f64 {
        match self.nodes[id.index()] {
            Stored::Const(b) => f64::from_bits(b),
            Stored::Prod(a, _) => self.as_const(self.children[a as usize]).unwrap_or(1.0),
            _ => 1.0,
        }
    }

    /// Splits a factor into (base, integer exponent).
    fn split_pow(&self, id: Id) -> (Id, i32) {
        match self.nodes[id.index()] {
            Stored::Pow(b, k) => (b, k),
            _ => (id, 1),
        }
    }

    /// Canonical product of already-canonical non-constant factors (no collection needed).
    fn prod_of(&mut self, fs: &mut [Id]) -> Id {
        match fs.len() {
            0 => self.num(1.0),
            1 => fs[0],
            _ => {
                fs.sort();
                self.intern_list(false, fs)
            }
        }
    }

    /// Σ terms, with flattening and collection of like terms.
    pub fn add(&mut self, terms: &[Id]) -> Id {
        let mut constant = 0.0;
        let mut coefs = self.maps.pop().unwrap_or_default();
        let mut stack = self.take_list();
        stack.extend(terms.iter().rev().copied());
        while let Some(t) = stack.pop() {
            if let Node::Sum(ts) = self.node(t) {
                stack.extend(ts.iter().rev().copied());
                continue;
            }
            match self.split_coef(t) {
                (c, None) => constant += c,
                // c·(a + b) → c·a + c·b: constants distribute over sums, so that s − s = 0
                // and like terms meet across nesting.
                (c, Some(rest)) if matches!(self.nodes[rest.index()], Stored::Sum(..)) => {
                    let inner = self.children_list(rest);
                    let k = self.num(c);
                    for &it in inner.iter().rev() {
                        let scaled = self.mul(&[k, it]);
                        stack.push(scaled);
                    }
                    self.give_list(inner);
                }
                (c, Some(rest)) => coefs.add(rest, c),
            }
        }
        // The stack is empty: it collects the terms.
        let mut out = stack;
        if constant != 0.0 {
            out.push(self.num(constant));
        }
        for (rest, c) in coefs.entries.drain(..) {
            if c == 0.0 {
                continue;
            }
            out.push(self.scale(c, rest));
        }
        coefs.clear();
        self.maps.push(coefs);
        let id = match out.len() {
            0 => self.num(0.0),
            1 => out[0],
            _ => {
                out.sort();
                self.intern_list(true, &out)
            }
        };
        self.give_list(out);
        id
    }

    /// The factors (base, power) that every term of the sum `s` carries, with the least power
    /// common to all (numeric coefficients aside), into `common` (empty); false when there is
    /// none. Read in place: no list per term.
    fn common_factors(&self, s: Id, common: &mut Vec<(Id, i32)>) -> bool {
        let Node::Sum(terms) = self.node(s) else { return false };
        // The power of base `b` among the factors of term `t`, if it has it.
        let power_in = |t: Id, b: Id| -> Option<i32> {
            match self.node(t) {
                Node::Prod(fs) => fs
                    .iter()
                    .filter(|&&f| self.as_const(f).is_none())
                    .map(|&f| self.split_pow(f))
                    .find(|&(c, _)| c == b)
                    .map(|(_, j)| j),
                Node::Const(_) => None,
                _ => Some(self.split_pow(t)).filter(|&(c, _)| c == b).map(|(_, j)| j),
            }
        };
        match self.node(terms[0]) {
            Node::Prod(fs) => {
                common.extend(fs.iter().filter(|&&f| self.as_const(f).is_none()).map(|&f| self.split_pow(f)))
            }
            Node::Const(_) => {}
            _ => common.push(self.split_pow(terms[0])),
        }
        for &t in &terms[1..] {
            if common.is_empty() {
                break;
            }
            common.retain_mut(|(b, k)| match power_in(t, *b) {
                Some(j) if j.signum() == k.signum() => {
                    *k = if *k > 0 { (*k).min(j) } else { (*k).max(j) };
                    true
                }
                _ => false,
            });
        }
        !common.is_empty()
    }

    /// c · t for a constant c and a non-constant, coefficient-free t.
    fn scale(&mut self, c: f64, t: Id) -> Id {
        if c == 1.0 {
            return t;
        }
        let k = self.num(c);
        let mut fs = self.take_list();
        fs.push(k);
        match self.node(t) {
            Node::Prod(ts) => fs.extend(ts.iter().copied()),
            _ => fs.push(t),
        }
        fs[1..].sort();
        let id = self.intern_list(false, &fs);
        self.give_list(fs);
        id
    }

    pub fn sub(&mut self, a: Id, b: Id) -> Id {
        let nb = self.neg(b);
        self.add(&[a, nb])
    }

    pub fn neg(&mut self, a: Id) -> Id {
        let m = self.num(-1.0);
        self.mul(&[m, a])
    }

    /// Π factors, with flattening, constant folding and collection of powers.
    pub fn mul(&mut self, factors: &[Id]) -> Id {
        let mut exps = self.exps.pop().unwrap_or_default();
        let mut list = self.take_list();
        let id = self.mul_with(factors, &mut exps, &mut list);
        exps.clear();
        self.exps.push(exps);
        self.give_list(list);
        id
    }

    /// [`Arena::mul`] with its working map and list (both empty) from the pool.
    fn mul_with(&mut self, factors: &[Id], exps: &mut SmallMap<i32>, list: &mut Vec<Id>) -> Id {
        let mut constant = 1.0;
        let stack = list;
        stack.extend(factors.iter().rev().copied());
        while let Some(f) = stack.pop() {
            match self.node(f) {
                Node::Prod(fs) => {
                    stack.extend(fs.iter().rev().copied());
                    continue;
                }
                Node::Const(b) => {
                    constant *= f64::from_bits(b);
                    continue;
                }
                _ => {}
            }
            // A factor whose terms are all negative, −(a + b), contributes its sign to the
            // coefficient: the product then holds (a + b), which a sum subtracts.
            if matches!(self.node(f), Node::Sum(ts) if ts.iter().all(|&t| self.coef_of(t) < 0.0)) {
                let ts = self.children_list(f);
                constant = -constant;
                let m = self.num(-1.0);
                let mut flipped = self.take_list();
                for &t in &ts {
                    let x = self.mul(&[m, t]);
                    flipped.push(x);
                }
                let pos = self.add(&flipped);
                self.give_list(flipped);
                self.give_list(ts);
                exps.add(pos, 1);
                continue;
            }
            let (base, k) = self.split_pow(f);
            exps.add(base, k);
        }
        if constant == 0.0 {
            return self.num(0.0);
        }
        // b⁻ᵏ·(b·x + b·y) → x + y: a sum factor whose every term carries a base that this
        // product divides by is divided through, so the reciprocal cancels instead of being
        // computed and multiplied (e.g. ŵa⁻¹·(ŵa·ŵb − ŵa·ρ1) = ŵb − ρ1).
        let mut sums = self.take_list();
        sums.extend(
            exps.entries
                .iter()
                .filter(|&&(b, k)| k == 1 && matches!(self.nodes[b.index()], Stored::Sum(..)))
                .map(|&(b, _)| b),
        );
        let mut common = self.factor_lists.pop().unwrap_or_default();
        for &s in &sums {
            common.clear();
            if !self.common_factors(s, &mut common) {
                continue;
            }
            let cancels = common.iter().any(|&(b, k)| exps.get(b).is_some_and(|j| j.signum() == -k.signum()));
            if cancels {
                let ts = self.children_list(s);
                let parts: Vec<Id> = common.iter().map(|&(b, k)| self.pow(b, -k)).collect();
                let inner: Vec<Id> = ts
                    .iter()
                    .map(|&t| {
                        let mut fs = parts.clone();
                        fs.push(t);
                        self.mul(&fs)
                    })
                    .collect();
                let mut all: Vec<Id> = vec![self.num(constant)];
                for &(b, k) in &exps.entries {
                    if b != s {
                        all.push(self.pow(b, k));
                    }
                }
                all.extend(common.iter().map(|&(b, k)| self.pow(b, k)));
                all.push(self.add(&inner));
                return self.mul(&all);
            }
        }
        self.give_list(sums);
        self.factor_lists.push(common);
        // The stack is empty: it collects the factors.
        let fs = stack;
        for (base, k) in exps.entries.drain(..) {
            if k == 0 {
                continue;
            }
            let p = self.pow(base, k);
            // pow may fold (sqrt(z)² → z) into something that is itself a product or constant.
            match self.node(p) {
                Node::Const(b) => constant *= f64::from_bits(b),
                Node::Prod(inner) => {
                    let inner = inner.to_vec();
                    let again = self.mul(&inner);
                    match self.node(again) {
                        Node::Prod(x) => fs.extend(x.iter().copied()),
                        Node::Const(b) => constant *= f64::from_bits(b),
                        _ => fs.push(again),
                    }
                }
                _ => fs.push(p),
            }
        }
        if fs.iter().any(|&f| matches!(self.nodes[f.index()], Stored::Const(_))) || has_dup_bases(self, fs) {
            // Rare re-collection after folding; recurse once on the flat list.
            let k = self.num(constant);
            fs.insert(0, k);
            return self.mul(fs);
        }
        if !constant.is_finite() {
            return self.num(constant);
        }
        if fs.is_empty() {
            return self.num(constant);
        }
        if constant == 1.0 {
            return self.prod_of(fs);
        }
        fs.sort();
        let k = self.num(constant);
        fs.insert(0, k);
        self.intern_list(false, fs)
    }

    pub fn div(&mut self, a: Id, b: Id) -> Id {
        let inv = self.pow(b, -1);
        self.mul(&[a, inv])
    }

    /// base^k for an integer k.
    pub fn pow(&mut self, base: Id, k: i32) -> Id {
        if k == 0 {
            return self.num(1.0);
        }
        if k == 1 {
            return base;
        }
        if let Some(c) = self.as_const(base) {
            return self.num(c.powi(k));
        }
        match self.shape(base) {
            Shape::Pow(b, j) => match j.checked_mul(k) {
                Some(m) => self.pow(b, m),
                None => {
                    if self.error.is_none() {
                        self.error = Some(ExprError::ExponentOverflow { outer: k, inner: j });
                    }
                    self.num(0.0)
                }
            },
            Shape::Prod => {
                let fs = self.children_list(base);
                let mut ps = self.take_list();
                for &f in &fs {
                    let p = self.pow(f, k);
                    ps.push(p);
                }
                let out = self.mul(&ps);
                self.give_list(ps);
                self.give_list(fs);
                out
            }
            // sqrt(z)^(2m) = z^m (z ≥ 0 wherever sqrt(z) is real).
            Shape::Call(Func::Sqrt, z) if k % 2 == 0 => self.pow(z, k / 2),
            _ => self.intern(Node::Pow(base, k)),
        }
    }

    pub fn call(&mut self, f: Func, z: Id) -> Id {
        if let Some(c) = self.as_const(z) {
            return self.num((f.table().eval)(c));
        }
        self.intern(Node::Call(f, z))
    }

    /// True when `id` mentions symbol `s` anywhere below it.
    pub fn depends_on(&self, id: Id, s: Id) -> bool {
        let mut seen = vec![false; self.len()];
        self.depends_rec(id, s, &mut seen)
    }

    fn depends_rec(&self, id: Id, s: Id, seen: &mut [bool]) -> bool {
        if id == s {
            return true;
        }
        if id < s || seen[id.index()] {
            return false;
        }
        seen[id.index()] = true;
        match self.node(id) {
            Node::Const(_) | Node::Sym(_) => false,
            Node::Sum(xs) | Node::Prod(xs) => xs.iter().any(|&x| self.depends_rec(x, s, seen)),
            Node::Pow(b, _) => self.depends_rec(b, s, seen),
            Node::Call(_, z) => self.depends_rec(z, s, seen),
        }
    }

    /// ∂e/∂s for a symbol node `s`.
    pub fn diff(&mut self, e: Id, s: Id) -> Id {
        let one = self.num(1.0);
        self.directional(e, &[(s, one)])
    }

    /// Directional derivative Σ_s ∂e/∂s · seed(s), by forward-mode chain rule on the tree (so
    /// the result keeps the structure of `e`: d(a·b) = da·b + a·db, not a sum of partials).
    /// Symbols without a seed have derivative 0.
    pub fn directional(&mut self, e: Id, seeds: &[(Id, Id)]) -> Id {
        let Some(min) = seeds.iter().map(|s| s.0).min() else { return self.num(0.0) };
        let mut memo = self.memos.pop().unwrap_or_default();
        for &(s, d) in seeds {
            memo.insert(s, d);
        }
        let d = self.dir_rec(e, min, &mut memo);
        memo.clear();
        self.memos.push(memo);
        d
    }

    fn dir_rec(&mut self, e: Id, min: Id, memo: &mut Memo) -> Id {
        if let Some(d) = memo.get(e) {
            return d;
        }
        // Children come before parents: a node older than every seed cannot contain one.
        let d = if e < min {
            self.num(0.0)
        } else {
            match self.shape(e) {
                Shape::Leaf => self.num(0.0),
                Shape::Sum => {
                    let ts = self.children_list(e);
                    let mut ds = self.take_list();
                    for &t in &ts {
                        let d = self.dir_rec(t, min, memo);
                        ds.push(d);
                    }
                    let d = self.add(&ds);
                    self.give_list(ds);
                    self.give_list(ts);
                    d
                }
                Shape::Prod => {
                    let fs = self.children_list(e);
                    let mut terms = self.take_list();
                    let mut others = self.take_list();
                    for i in 0..fs.len() {
                        let di = self.dir_rec(fs[i], min, memo);
                        if self.is_zero(di) {
                            continue;
                        }
                        others.clear();
                        others.extend(fs.iter().enumerate().filter(|&(j, _)| j != i).map(|(_, &f)| f));
                        others.push(di);
                        let t = self.mul(&others);
                        terms.push(t);
                    }
                    let d = self.add(&terms);
                    self.give_list(others);
                    self.give_list(terms);
                    self.give_list(fs);
                    d
                }
                Shape::Pow(b, k) => {
                    let db = self.dir_rec(b, min, memo);
                    if self.is_zero(db) {
                        self.num(0.0)
                    } else {
                        let kk = self.num(k as f64);
                        let p = self.pow(b, k - 1);
                        self.mul(&[kk, p, db])
                    }
                }
                Shape::Call(f, z) => {
                    let dz = self.dir_rec(z, min, memo);
                    if self.is_zero(dz) {
                        self.num(0.0)
                    } else {
                        let df = f.derivative(self, e, z);
                        self.mul(&[df, dz])
                    }
                }
            }
        };
        memo.insert(e, d);
        d
    }

    /// Replaces symbols by expressions (pairs symbol → expression) and re-simplifies.
    pub fn substitute(&mut self, e: Id, map: &[(Id, Id)]) -> Id {
        let Some(min) = map.iter().map(|m| m.0).min() else { return e };
        let mut memo = self.memos.pop().unwrap_or_default();
        for &(s, x) in map {
            memo.insert(s, x);
        }
        let out = self.subst_rec(e, min, &mut memo);
        memo.clear();
        self.memos.push(memo);
        out
    }

    /// A node older than every substituted symbol cannot contain one, and a node none of whose
    /// children changed is its own canonical rebuild: both come back as they are, so only the
    /// part that mentions a symbol is rebuilt.
    fn subst_rec(&mut self, e: Id, min: Id, memo: &mut Memo) -> Id {
        if e < min {
            return e;
        }
        if let Some(d) = memo.get(e) {
            return d;
        }
        let out = match self.shape(e) {
            Shape::Leaf => e,
            shape @ (Shape::Sum | Shape::Prod) => {
                let ts = self.children_list(e);
                let mut xs = self.take_list();
                let mut changed = false;
                for &t in &ts {
                    let x = self.subst_rec(t, min, memo);
                    changed |= x != t;
                    xs.push(x);
                }
                let out = if !changed {
                    e
                } else if matches!(shape, Shape::Sum) {
                    self.add(&xs)
                } else {
                    self.mul(&xs)
                };
                self.give_list(xs);
                self.give_list(ts);
                out
            }
            Shape::Pow(b, k) => {
                let x = self.subst_rec(b, min, memo);
                if x == b { e } else { self.pow(x, k) }
            }
            Shape::Call(f, z) => {
                let x = self.subst_rec(z, min, memo);
                if x == z { e } else { self.call(f, x) }
            }
        };
        memo.insert(e, out);
        out
    }

    /// Evaluates every node up to and including `max` given symbol values (by symbol index).
    /// Returns the value of each node, indexed by id.
    pub fn eval_all(&self, max: Id, symbols: &[f64]) -> Vec<f64> {
        let mut v = vec![0.0; max.index() + 1];
        for i in 0..=max.index() {
            v[i] = match self.node(Id(i as u32)) {
                Node::Const(b) => f64::from_bits(b),
                Node::Sym(k) => symbols.get(k as usize).copied().unwrap_or(f64::NAN),
                Node::Sum(ts) => ts.iter().map(|t| v[t.index()]).sum(),
                Node::Prod(fs) => fs.iter().map(|f| v[f.index()]).product(),
                Node::Pow(b, k) => v[b.index()].powi(k),
                Node::Call(f, z) => (f.table().eval)(v[z.index()]),
            };
        }
        v
    }

    /// The nodes that `roots` are computed from, roots included, in ascending order (children
    /// precede parents in the arena, so this is an evaluation order for [`eval_into`](Self::eval_into)).
    pub fn reachable(&self, roots: &[Id]) -> Vec<Id> {
        let mut seen = vec![false; self.len()];
        let mut stack: Vec<Id> = roots.to_vec();
        while let Some(id) = stack.pop() {
            if std::mem::replace(&mut seen[id.index()], true) {
                continue;
            }
            match self.node(id) {
                Node::Const(_) | Node::Sym(_) => {}
                Node::Sum(xs) | Node::Prod(xs) => stack.extend_from_slice(xs),
                Node::Pow(b, _) => stack.push(b),
                Node::Call(_, z) => stack.push(z),
            }
        }
        (0..self.len()).filter(|&i| seen[i]).map(|i| Id(i as u32)).collect()
    }

    /// Evaluates the nodes `order` (ascending and closed under children, as from
    /// [`reachable`](Self::reachable)) into `v[node]`, leaving the other entries of `v` alone:
    /// the allocation-free form of [`eval_all`](Self::eval_all) for many points, with the same
    /// arithmetic per node and so the same bits. `v.len()` must exceed the largest node.
    pub fn eval_into(&self, order: &[Id], symbols: &[f64], v: &mut [f64]) {
        for &id in order {
            let x = match self.node(id) {
                Node::Const(b) => f64::from_bits(b),
                Node::Sym(k) => symbols.get(k as usize).copied().unwrap_or(f64::NAN),
                Node::Sum(ts) => ts.iter().map(|t| v[t.index()]).sum(),
                Node::Prod(fs) => fs.iter().map(|f| v[f.index()]).product(),
                Node::Pow(b, k) => v[b.index()].powi(k),
                Node::Call(f, z) => (f.table().eval)(v[z.index()]),
            };
            v[id.index()] = x;
        }
    }

    /// Value of one expression.
    pub fn eval(&self, e: Id, symbols: &[f64]) -> f64 {
        self.eval_all(e, symbols)[e.index()]
    }
}

fn has_dup_bases(ar: &Arena, fs: &[Id]) -> bool {
    // Pairwise for the usual short products (no allocation on every `mul`), sorted past that.
    if fs.len() <= 16 {
        return (1..fs.len()).any(|i| {
            let b = ar.split_pow(fs[i]).0;
            fs[..i].iter().any(|&f| ar.split_pow(f).0 == b)
        });
    }
    let mut bases: Vec<Id> = fs.iter().map(|&f| ar.split_pow(f).0).collect();
    bases.sort();
    bases.windows(2).any(|w| w[0] == w[1])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_consing_shares_equal_expressions() {
        let mut ar = Arena::new();
        let x = ar.sym("x");
        let y = ar.sym("y");
        let a = ar.add(&[x, y]);
        let b = ar.add(&[y, x]);
        assert_eq!(a, b);
    }

    #[test]
    fn like_terms_and_powers_collect() {
        let mut ar = Arena::new();
        let x = ar.sym("x");
        let y = ar.sym("y");
        let two = ar.num(2.0);
        let tx = ar.mul(&[two, x]);
        let s = ar.add(&[tx, x, y]);
        let three = ar.num(3.0);
        let t3 = ar.mul(&[three, x]);
        assert_eq!(s, ar.add(&[t3, y]));
        let xx = ar.mul(&[x, x, y]);
        let x2 = ar.pow(x, 2);
        assert_eq!(xx, ar.mul(&[x2, y]));
        let q = ar.div(xx, x2);
        assert_eq!(q, y);
        let z = ar.sub(s, s);
        assert!(ar.is_zero(z));
    }

    #[test]
    fn neutral_elements_and_folding() {
        let mut ar = Arena::new();
        let x = ar.sym("x");
        let zero = ar.num(0.0);
        let one = ar.num(1.0);
        assert_eq!(ar.add(&[x, zero]), x);
        assert_eq!(ar.mul(&[x, one]), x);
        assert!(ar.is_zero(ar.clone().mul(&[x, zero])));
        let four = ar.num(4.0);
        let two = ar.call(Func::Sqrt, four);
        assert_eq!(ar.as_const(two), Some(2.0));
        let s = ar.call(Func::Sqrt, x);
        let s2 = ar.mul(&[s, s]);
        assert_eq!(s2, x);
    }

    #[test]
    fn children_precede_parents() {
        let mut ar = Arena::new();
        let x = ar.sym("x");
        let t = ar.call(Func::Tanh, x);
        let d = ar.diff(t, x);
        let dd = ar.diff(d, x);
        for i in 0..ar.len() {
            let id = Id(i as u32);
            let kids: Vec<Id> = match ar.node(id) {
                Node::Sum(v) | Node::Prod(v) => v.to_vec(),
                Node::Pow(b, _) => vec![b],
                Node::Call(_, z) => vec![z],
                _ => vec![],
            };
            assert!(kids.iter().all(|&k| k < id), "node {i} {:?}", ar.node(id));
        }
        assert!(dd > d);
    }
}
