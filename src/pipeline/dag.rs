//! `pipeline dag`: the stage graph as Mermaid or Graphviz dot.

use super::spec::Pipeline;

fn node_id(i: usize) -> String {
    format!("s{i}")
}

/// Edges (upstream index, downstream index, label "output→input"), deduplicated, in order.
fn edges(p: &Pipeline) -> Vec<(usize, usize, String)> {
    let mut out = Vec::new();
    for (j, inst) in p.instances.iter().enumerate() {
        for (input, refs) in &inst.inputs {
            for r in refs {
                let i = p.index(&r.stage).expect("resolved");
                let label = if &r.output == input { input.clone() } else { format!("{}→{input}", r.output) };
                if !out.iter().any(|(a, b, l)| *a == i && *b == j && *l == label) {
                    out.push((i, j, label));
                }
            }
        }
    }
    out
}

pub fn mermaid(p: &Pipeline) -> String {
    let mut s = String::from("graph TD\n");
    for (i, inst) in p.instances.iter().enumerate() {
        s.push_str(&format!("  {}[\"{}<br/><i>{}</i>\"]\n", node_id(i), inst.name.replace('"', "'"), inst.kind.kind()));
    }
    for (a, b, l) in edges(p) {
        s.push_str(&format!("  {} -->|{}| {}\n", node_id(a), l, node_id(b)));
    }
    s
}

pub fn dot(p: &Pipeline) -> String {
    let mut s = format!("digraph \"{}\" {{\n  rankdir=TB;\n  node [shape=box];\n", p.name);
    for (i, inst) in p.instances.iter().enumerate() {
        s.push_str(&format!(
            "  {} [label=\"{}\\n({})\"];\n",
            node_id(i),
            inst.name.replace('"', "'"),
            inst.kind.kind()
        ));
    }
    for (a, b, l) in edges(p) {
        s.push_str(&format!("  {} -> {} [label=\"{}\"];\n", node_id(a), node_id(b), l));
    }
    s.push_str("}\n");
    s
}
