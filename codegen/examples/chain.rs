//! Prints the chain model of order n (issue 11), nonlinear in every equation:
//! `dot x_i = x_{i+1} - k_i * sin(x_i) * x1`, the last with `u` for `x_{n+1}`.
//!
//! `cargo run -p codegen --example chain -- 8 > chain_8.model`

/// The model text of the chain of order `n` (n ≥ 2).
pub fn chain_model(n: usize) -> String {
    let list = |p: &str| (1..=n).map(|i| format!("{p}{i}")).collect::<Vec<_>>().join(", ");
    let mut s = format!(
        "// Chain of order {n}, nonlinear in every equation.\nstates {};\ninput u;\nestimated {};\nknown;\ngains {};\n",
        list("x"),
        list("k"),
        list("rho")
    );
    for i in 1..=n {
        let next = if i < n { format!("x{}", i + 1) } else { "u".to_string() };
        s.push_str(&format!("dot x{i} = {next} - k{i} * sin(x{i}) * x1;\n"));
    }
    s
}

fn main() {
    let n: usize = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(6);
    print!("{}", chain_model(n.max(2)));
}
