//! Topology inference (§III-E): minimum spanning tree over the joint residuals, the root as the
//! link that moves least, and joints oriented from parent to child away from the root.

use petgraph::algo::min_spanning_tree;
use petgraph::data::Element;
use petgraph::graph::UnGraph;

/// The kinematic tree: root and (parent, child) edges in breadth-first order from the root.
#[derive(Clone, Debug, PartialEq)]
pub struct Tree {
    /// The root link.
    pub root: usize,
    /// Edges (parent, child), parents before their children, siblings by index.
    pub edges: Vec<(usize, usize)>,
}

/// Builds the tree from a symmetric residual matrix (`residual[a][b]`, None where no joint could
/// be fitted) and the root. Links left disconnected (no finite residual to the rest) get no
/// edge: the tree then has fewer than L - 1 edges, which discovery reports as an error.
pub fn spanning_tree(residual: &[Vec<Option<f64>>], root: usize) -> Tree {
    let l = residual.len();
    let mut g = UnGraph::<usize, f64>::new_undirected();
    let nodes: Vec<_> = (0..l).map(|i| g.add_node(i)).collect();
    for a in 0..l {
        for b in a + 1..l {
            if let Some(r) = residual[a][b].filter(|r| r.is_finite()) {
                g.add_edge(nodes[a], nodes[b], r);
            }
        }
    }
    let mut adj = vec![Vec::new(); l];
    for e in min_spanning_tree(&g) {
        if let Element::Edge { source, target, .. } = e {
            adj[source].push(target);
            adj[target].push(source);
        }
    }
    orient(&adj, root)
}

/// Orients an undirected tree (adjacency lists) away from `root`, breadth first.
pub fn orient(adj: &[Vec<usize>], root: usize) -> Tree {
    let mut seen = vec![false; adj.len()];
    let mut queue = std::collections::VecDeque::from([root]);
    seen[root] = true;
    let mut edges = Vec::new();
    while let Some(p) = queue.pop_front() {
        let mut children: Vec<usize> = adj[p].iter().copied().filter(|&c| !seen[c]).collect();
        children.sort_unstable();
        for c in children {
            seen[c] = true;
            edges.push((p, c));
            queue.push_back(c);
        }
    }
    Tree { root, edges }
}

/// The link whose centroid moves least: smallest mean distance from its first seen position.
pub fn least_moving(centroid_paths: &[Vec<Option<[f64; 3]>>]) -> usize {
    let score = |path: &Vec<Option<[f64; 3]>>| {
        let mut seen = path.iter().flatten();
        let Some(first) = seen.next() else {
            return f64::INFINITY;
        };
        let (mut sum, mut n) = (0.0, 0usize);
        for p in path.iter().flatten() {
            sum +=
                ((p[0] - first[0]).powi(2) + (p[1] - first[1]).powi(2) + (p[2] - first[2]).powi(2))
                    .sqrt();
            n += 1;
        }
        sum / n.max(1) as f64
    };
    (0..centroid_paths.len())
        .min_by(|&a, &b| score(&centroid_paths[a]).total_cmp(&score(&centroid_paths[b])))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_is_recovered_from_residuals() {
        // True chain 2 - 0 - 1 - 3: adjacent pairs have small residuals.
        let small = [(0, 2), (0, 1), (1, 3)];
        let r: Vec<Vec<Option<f64>>> = (0..4)
            .map(|a| {
                (0..4)
                    .map(|b| {
                        let adjacent = small.contains(&(a, b)) || small.contains(&(b, a));
                        (a != b).then(|| {
                            if adjacent {
                                1e-8
                            } else {
                                1e-4 + (a + b) as f64 * 1e-6
                            }
                        })
                    })
                    .collect()
            })
            .collect();
        let tree = spanning_tree(&r, 2);
        assert_eq!(tree.root, 2);
        assert_eq!(tree.edges, vec![(2, 0), (0, 1), (1, 3)]);
    }

    #[test]
    fn root_is_the_link_that_moves_least() {
        let still = vec![Some([0.0, 0.0, 1.0]), Some([0.001, 0.0, 1.0]), None];
        let moving = vec![
            Some([0.1, 0.0, 1.0]),
            Some([0.2, 0.0, 1.0]),
            Some([0.3, 0.0, 1.0]),
        ];
        assert_eq!(least_moving(&[moving.clone(), still, moving]), 1);
    }
}
