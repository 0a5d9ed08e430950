//! A KD-tree over 3-D points for nearest-neighbour queries: k-NN, and the nearest point within a
//! bound (the GICP correspondence search), optionally warm-started from a known candidate.
//!
//! Layout: one flat `Vec` of nodes in depth-first order (the left child follows its parent), leaves
//! of at most [`LEAF_SIZE`] points, and the points copied as `f32` in leaf order so that a leaf is
//! one contiguous run of memory. Inner nodes split at the median of the axis of widest extent and
//! keep the largest coordinate of their left child and the smallest of their right one along it.
//! Queries keep a lower bound of the squared distance from the query to the points of each node
//! (Arya & Mount's incremental distance, with the children's ranges in place of the split plane:
//! the gap between them prunes more in sparse regions).
//!
//! A k-NN query with a finite bound (the covariances give one from the previous point's
//! neighbours) appends every point within the bound to a buffer without a branch, shrinks the bound
//! to the k-th distance when the buffer fills, and sorts the few collected at the end; one without a
//! bound inserts each point found into a sorted list of the best k. Both give the k nearest,
//! nearest first, equal distances in leaf order.
//!
//! Coordinates are `f32`: a LiDAR point 100 m away is held to 4 µm, far below any voxel or
//! correspondence distance; callers compute residuals from their own `f64` points (the HDL-32 pair
//! registers within 1 mm of small_gicp's answer, see `tests/integration/odometry_gicp.rs`). On the HDL-32
//! target (6,147 points) a build takes 0.57–0.61 ms, 0.38 ms on two threads ([`KdTree::build_with`],
//! criterion `kdtree_build`, `kdtree_build_t2`). Leaves of 24
//! points were slower for both queries than 12 (11.2 ms against 10.0 ms for the 6,147 20-NN
//! queries of the HDL-32 target; 1.60 ms against 1.21 ms for the nearest points). The `kiddo` crate
//! was not compared.

use std::sync::Arc;

use super::parallel::Parallel;

/// Most points in one leaf.
pub const LEAF_SIZE: usize = 12;

const LEAF: u32 = 3;

#[derive(Debug, Clone, Copy)]
struct Node {
    /// Split axis 0..=2, or [`LEAF`].
    kind: u32,
    /// Inner: index of the right child (the left one is the next node). Leaf: first point.
    a: u32,
    /// Leaf: one past the last point.
    b: u32,
    /// Inner: the largest coordinate along the axis in the left child ...
    lo: f32,
    /// ... and the smallest in the right child (`lo <= hi`). The gap between them prunes more
    /// than the split plane alone in sparse regions.
    hi: f32,
}

impl Node {
    /// The child to visit first for `q` (the one whose points' range along the axis is nearer),
    /// the other one, the distance along the axis from `q` to the other one's points, and the axis.
    #[inline(always)]
    fn children(&self, node: usize, q: &[f32; 3]) -> (usize, usize, f32, usize) {
        let axis = self.kind as usize;
        let qa = q[axis];
        let to_left = qa - self.lo;
        let to_right = self.hi - qa;
        // whichever is first, the other is at least as far: its distance is >= 0
        if to_left <= to_right {
            (node + 1, self.a as usize, to_right, axis)
        } else {
            (self.a as usize, node + 1, to_left, axis)
        }
    }
}

/// A KD-tree; see the module documentation.
#[derive(Debug, Clone)]
pub struct KdTree {
    nodes: Vec<Node>,
    points: Vec<[f32; 3]>,
    indices: Vec<u32>,
}

/// Squared distance between two `f32` points.
#[inline(always)]
pub fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

impl KdTree {
    /// Builds the tree over `points` (an empty slice gives an empty tree that finds nothing).
    pub fn build(points: &[[f64; 3]]) -> KdTree {
        let n = points.len().min(u32::MAX as usize);
        let mut indices: Vec<u32> = (0..n as u32).collect();
        let pts32: Vec<[f32; 3]> = points.iter().take(n).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
        let mut nodes = Vec::with_capacity(2 * n / LEAF_SIZE + 2);
        if n > 0 {
            build_node(&pts32, &mut indices, 0, &mut nodes);
        }
        let points = indices.iter().filter_map(|&i| pts32.get(i as usize).copied()).collect();
        KdTree { nodes, points, indices }
    }

    /// [`KdTree::build`] with the subtrees below the first levels built on the threads of `par`:
    /// the same tree.
    pub fn build_with(points: &[[f64; 3]], par: Parallel<'_>) -> KdTree {
        let threads = par.threads();
        let n = points.len().min(u32::MAX as usize);
        if threads == 1 || n < 2048 {
            return KdTree::build(points);
        }
        let pts32: Arc<Vec<[f32; 3]>> =
            Arc::new(points.iter().take(n).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect());
        let mut indices: Vec<u32> = (0..n as u32).collect();
        let mut top = Vec::new();
        let mut subtrees = Vec::new();
        build_top(&pts32, &mut indices, 0, threads.next_power_of_two().trailing_zeros(), &mut top, &mut subtrees);
        let subtrees = Arc::new(subtrees);
        let (pts, jobs) = (pts32.clone(), subtrees.clone());
        let built: Vec<(Vec<u32>, Vec<Node>)> = par.map(subtrees.len(), move |j| {
            let Some((start, idx)) = jobs.get(j) else { return (Vec::new(), Vec::new()) };
            let mut idx = idx.clone();
            let mut nodes = Vec::with_capacity(2 * idx.len() / LEAF_SIZE + 2);
            build_node(&pts, &mut idx, *start, &mut nodes);
            (idx, nodes)
        });
        for ((start, _), (idx, _)) in subtrees.iter().zip(&built) {
            if let Some(dst) = indices.get_mut(*start..*start + idx.len()) {
                dst.copy_from_slice(idx);
            }
        }
        let built: Vec<Vec<Node>> = built.into_iter().map(|(_, nodes)| nodes).collect();
        let mut nodes = Vec::with_capacity(top.len() + built.iter().map(Vec::len).sum::<usize>());
        splice(&top, 0, &built, &mut nodes);
        let points = indices.iter().filter_map(|&i| pts32.get(i as usize).copied()).collect();
        KdTree { nodes, points, indices }
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The points as the tree holds them (`f32`, leaf order): slot `i` is original point `order()[i]`.
    pub fn points_f32(&self) -> &[[f32; 3]] {
        &self.points
    }

    /// The original index of each point in the tree's own (leaf) order.
    pub fn order(&self) -> &[u32] {
        &self.indices
    }

    /// Renumbers the points so that an index returned by a query is the position in leaf order
    /// ([`KdTree::order`] becomes the identity): for a caller that stores its points in that order.
    pub fn renumber_in_leaf_order(&mut self) {
        for (i, idx) in self.indices.iter_mut().enumerate() {
            *idx = i as u32;
        }
    }

    /// The `k` nearest points to `q` within squared distance `max_d2` (use `f32::INFINITY` for no
    /// bound), nearest first, as `(squared distance, index)` into `out` (cleared first). Points at
    /// equal distance are taken and come in leaf order, so the answer does not depend on how the
    /// tree is searched.
    ///
    /// With a finite bound the points within it are collected without ordering them (a branch-free
    /// append per point), the bound shrinking to the k-th distance whenever more than
    /// `k + LEAF_SIZE` have been collected; they are sorted at the end and the first k kept. Without
    /// a bound each point found is inserted into a sorted list of the best k.
    pub fn knn(&self, q: &[f32; 3], k: usize, max_d2: f32, out: &mut Vec<(f32, u32)>) {
        out.clear();
        if k == 0 || self.nodes.is_empty() {
            return;
        }
        if max_d2 < f32::INFINITY {
            out.resize(k + 2 * LEAF_SIZE, (f32::INFINITY, u32::MAX));
            let mut c = Collect { bound: max_d2, n: 0, k, buf: out.as_mut_slice() };
            let mut off = [0.0f32; 3];
            self.collect_node(0, q, 0.0, &mut off, &mut c);
            let n = c.n;
            out.truncate(n);
            // one sort of the few collected (20-30 for the covariances' bound), then the best k
            out.sort_unstable_by_key(distance_key);
            out.truncate(k);
        } else {
            // `out` is used as a sorted array of k entries, unfilled ones at infinity; a point must
            // beat the k-th
            out.resize(k, (f32::INFINITY, u32::MAX));
            let mut search = Knn { worst: f32::INFINITY, worst_key: u64::MAX, out: out.as_mut_slice() };
            let mut off = [0.0f32; 3];
            self.knn_node(0, q, 0.0, &mut off, &mut search);
            out.retain(|e| e.1 != u32::MAX);
        }
        for e in out.iter_mut() {
            e.1 = self.indices.get(e.1 as usize).copied().unwrap_or(u32::MAX);
        }
    }

    fn knn_node(&self, node: usize, q: &[f32; 3], rd: f32, off: &mut [f32; 3], s: &mut Knn<'_>) {
        let Some(n) = self.nodes.get(node) else { return };
        if n.kind == LEAF {
            let pts = self.points.get(n.a as usize..n.b as usize).unwrap_or(&[]);
            for (p, slot) in pts.iter().zip(n.a..) {
                let d = dist2(p, q);
                if d <= s.worst && distance_key(&(d, slot)) < s.worst_key {
                    s.insert(d, slot);
                }
            }
            return;
        }
        let (near, far, cut, axis) = n.children(node, q);
        self.knn_node(near, q, rd, off, s);
        // the far child is beyond `cut` along the axis, farther than the bound `off` held for this
        // node: replace that term (Arya & Mount's incremental distance)
        let old = off[axis];
        let far_rd = rd - old * old + cut * cut;
        if far_rd <= s.worst {
            off[axis] = cut;
            self.knn_node(far, q, far_rd, off, s);
            off[axis] = old;
        }
    }

    fn collect_node(&self, node: usize, q: &[f32; 3], rd: f32, off: &mut [f32; 3], c: &mut Collect<'_>) {
        let Some(n) = self.nodes.get(node) else { return };
        if n.kind == LEAF {
            if c.n + LEAF_SIZE > c.buf.len() {
                c.compact();
            }
            let pts = self.points.get(n.a as usize..n.b as usize).unwrap_or(&[]);
            for (p, slot) in pts.iter().zip(n.a..) {
                let d = dist2(p, q);
                // written always, kept when within the bound: no branch to mispredict
                if let Some(e) = c.buf.get_mut(c.n) {
                    *e = (d, slot);
                }
                c.n += usize::from(d <= c.bound);
            }
            return;
        }
        let (near, far, cut, axis) = n.children(node, q);
        self.collect_node(near, q, rd, off, c);
        // the far child is beyond `cut` along the axis, farther than the bound `off` held for this
        // node: replace that term (Arya & Mount's incremental distance)
        let old = off[axis];
        let far_rd = rd - old * old + cut * cut;
        if far_rd <= c.bound {
            off[axis] = cut;
            self.collect_node(far, q, far_rd, off, c);
            off[axis] = old;
        }
    }

    /// The nearest point to `q` with squared distance at most `max_d2`, as `(index, squared distance)`.
    pub fn nearest_within(&self, q: &[f32; 3], max_d2: f32) -> Option<(u32, f32)> {
        self.nearest_within_from(q, max_d2, None)
    }

    /// [`KdTree::nearest_within`], starting from a candidate `(index, squared distance)` known to
    /// be within reach (e.g. the previous correspondence): the search then only visits cells that
    /// could hold a nearer point. The answer is the same as without the candidate, except between
    /// points at exactly equal distance.
    pub fn nearest_within_from(&self, q: &[f32; 3], max_d2: f32, candidate: Option<(u32, f32)>) -> Option<(u32, f32)> {
        if self.nodes.is_empty() {
            return None;
        }
        let mut best = (u32::MAX, max_d2);
        let mut found = false;
        if let Some((i, d)) = candidate
            && d <= max_d2
        {
            best = (i, d);
            found = true;
        }
        // slots are used internally; a candidate arrives as an index
        let mut slot_best = (u32::MAX, best.1);
        let mut off = [0.0f32; 3];
        self.nearest_node(0, q, 0.0, &mut off, &mut slot_best);
        if slot_best.0 != u32::MAX && (!found || slot_best.1 < best.1) {
            let idx = self.indices.get(slot_best.0 as usize).copied()?;
            return Some((idx, slot_best.1));
        }
        if found { Some(best) } else { None }
    }

    fn nearest_node(&self, node: usize, q: &[f32; 3], rd: f32, off: &mut [f32; 3], best: &mut (u32, f32)) {
        let Some(n) = self.nodes.get(node) else { return };
        if n.kind == LEAF {
            let pts = self.points.get(n.a as usize..n.b as usize).unwrap_or(&[]);
            for (p, slot) in pts.iter().zip(n.a..) {
                let d = dist2(p, q);
                if d < best.1 || (d == best.1 && best.0 == u32::MAX) {
                    *best = (slot, d);
                }
            }
            return;
        }
        let (near, far, cut, axis) = n.children(node, q);
        self.nearest_node(near, q, rd, off, best);
        // the far child is beyond `cut` along the axis, farther than the bound `off` held for this
        // node: replace that term (Arya & Mount's incremental distance)
        let old = off[axis];
        let far_rd = rd - old * old + cut * cut;
        if far_rd <= best.1 {
            off[axis] = cut;
            self.nearest_node(far, q, far_rd, off, best);
            off[axis] = old;
        }
    }
}

struct Knn<'a> {
    /// The k-th best so far (infinity until k are found): a point farther cannot enter ...
    worst: f32,
    /// ... nor one as far in a later slot: the k-th best's [`distance_key`].
    worst_key: u64,
    /// Sorted by [`distance_key`], `k` entries; unfilled ones are at infinity.
    out: &'a mut [(f32, u32)],
}

impl Knn<'_> {
    #[inline(always)]
    fn insert(&mut self, d: f32, slot: u32) {
        let key = distance_key(&(d, slot));
        let mut j = self.out.len() - 1;
        while j > 0 {
            let prev = self.out[j - 1];
            if distance_key(&prev) <= key {
                break;
            }
            self.out[j] = prev;
            j -= 1;
        }
        self.out[j] = (d, slot);
        let last = self.out[self.out.len() - 1];
        if last.1 != u32::MAX {
            self.worst = last.0;
            self.worst_key = distance_key(&last);
        }
    }
}

/// Orders `(squared distance, slot)` by distance, then slot: the bits of a non-negative `f32` order
/// as the values do.
#[inline(always)]
fn distance_key(e: &(f32, u32)) -> u64 {
    (u64::from(e.0.to_bits()) << 32) | u64::from(e.1)
}

/// The points within a bound, unordered: `buf[..n]`.
struct Collect<'a> {
    bound: f32,
    n: usize,
    k: usize,
    /// At least `k + 2 * LEAF_SIZE` entries: a leaf is scanned only with room for all its points.
    buf: &'a mut [(f32, u32)],
}

impl Collect<'_> {
    /// Keeps the `k` nearest collected so far and shrinks the bound to the k-th distance.
    fn compact(&mut self) {
        let Some(live) = self.buf.get_mut(..self.n) else { return };
        if self.k == 0 || live.len() <= self.k {
            return;
        }
        let (_, kth, _) = live.select_nth_unstable_by_key(self.k - 1, distance_key);
        self.bound = self.bound.min(kth.0);
        self.n = self.k;
    }
}

/// Splits `idx` (more than [`LEAF_SIZE`] indices into `pts`) at the median of the axis of widest
/// extent: the inner node (without its right child yet) and the left child's length.
fn split(pts: &[[f32; 3]], idx: &mut [u32]) -> (Node, usize) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for &i in idx.iter() {
        if let Some(p) = pts.get(i as usize) {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
    }
    let ext = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
        0
    } else if ext[1] >= ext[2] {
        1
    } else {
        2
    };
    let mid = idx.len() / 2;
    let coord = |i: &u32| pts.get(*i as usize).map_or(0.0, |p| p[axis]);
    idx.select_nth_unstable_by(mid, |a, b| coord(a).total_cmp(&coord(b)));
    let (left, right) = idx.split_at(mid);
    // the right child's smallest coordinate is the median; the left child's largest is found
    let right_min = right.first().map_or(0.0, coord);
    let left_max = left.iter().map(coord).fold(f32::NEG_INFINITY, f32::max);
    (Node { kind: axis as u32, a: 0, b: 0, lo: left_max, hi: right_min }, mid)
}

fn leaf(start: usize, len: usize) -> Node {
    Node { kind: LEAF, a: start as u32, b: (start + len) as u32, lo: 0.0, hi: 0.0 }
}

/// Builds the subtree over `idx` (indices into `pts`, the points `start..` in leaf order) and
/// appends its nodes.
fn build_node(pts: &[[f32; 3]], idx: &mut [u32], start: usize, nodes: &mut Vec<Node>) {
    if idx.len() <= LEAF_SIZE {
        nodes.push(leaf(start, idx.len()));
        return;
    }
    let here = nodes.len();
    let (node, mid) = split(pts, idx);
    nodes.push(node);
    let (left, right) = idx.split_at_mut(mid);
    build_node(pts, left, start, nodes);
    let right_at = nodes.len() as u32;
    if let Some(n) = nodes.get_mut(here) {
        n.a = right_at;
    }
    build_node(pts, right, start + mid, nodes);
}

/// A subtree left to a task: the node stands for subtree `a` of the list.
const SUBTREE: u32 = 4;

/// [`build_node`] down to `depth` levels; below, each subtree becomes a [`SUBTREE`] node and an
/// entry `(start, indices)` of `subtrees`.
fn build_top(
    pts: &[[f32; 3]],
    idx: &mut [u32],
    start: usize,
    depth: u32,
    nodes: &mut Vec<Node>,
    subtrees: &mut Vec<(usize, Vec<u32>)>,
) {
    if idx.len() <= LEAF_SIZE {
        nodes.push(leaf(start, idx.len()));
        return;
    }
    if depth == 0 {
        nodes.push(Node { kind: SUBTREE, a: subtrees.len() as u32, b: 0, lo: 0.0, hi: 0.0 });
        subtrees.push((start, idx.to_vec()));
        return;
    }
    let here = nodes.len();
    let (node, mid) = split(pts, idx);
    nodes.push(node);
    let (left, right) = idx.split_at_mut(mid);
    build_top(pts, left, start, depth - 1, nodes, subtrees);
    let right_at = nodes.len() as u32;
    if let Some(n) = nodes.get_mut(here) {
        n.a = right_at;
    }
    build_top(pts, right, start + mid, depth - 1, nodes, subtrees);
}

/// Appends the subtree of `top` at `at` to `out` in depth-first order, each [`SUBTREE`] node
/// replaced by the nodes built for it (their right-child indices moved by where they land).
fn splice(top: &[Node], at: usize, built: &[Vec<Node>], out: &mut Vec<Node>) {
    let Some(&n) = top.get(at) else { return };
    match n.kind {
        SUBTREE => {
            let base = out.len() as u32;
            for m in built.get(n.a as usize).map_or(&[][..], Vec::as_slice) {
                out.push(if m.kind == LEAF { *m } else { Node { a: m.a + base, ..*m } });
            }
        }
        LEAF => out.push(n),
        _ => {
            let here = out.len();
            out.push(n);
            splice(top, at + 1, built, out);
            let right_at = out.len() as u32;
            if let Some(m) = out.get_mut(here) {
                m.a = right_at;
            }
            splice(top, n.a as usize, built, out);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute_knn(pts: &[[f64; 3]], q: &[f32; 3], k: usize, max_d2: f32) -> Vec<f32> {
        let mut d: Vec<f32> =
            pts.iter().map(|p| dist2(&[p[0] as f32, p[1] as f32, p[2] as f32], q)).filter(|&d| d <= max_d2).collect();
        d.sort_by(f32::total_cmp);
        d.truncate(k);
        d
    }

    fn cloud() -> impl Strategy<Value = Vec<[f64; 3]>> {
        prop::collection::vec(prop::array::uniform3(-20.0f64..20.0), 0..400)
    }

    proptest! {
        #[test]
        fn knn_finds_the_same_distances_as_brute_force(
            pts in cloud(), q in prop::array::uniform3(-25.0f32..25.0), k in 1usize..30, r in 0.5f32..30.0
        ) {
            let tree = KdTree::build(&pts);
            let mut out = Vec::new();
            for bound in [f32::INFINITY, r * r] {
                tree.knn(&q, k, bound, &mut out);
                let got: Vec<f32> = out.iter().map(|e| e.0).collect();
                prop_assert_eq!(&got, &brute_knn(&pts, &q, k, bound));
                for &(d, i) in &out {
                    let p = pts[i as usize];
                    prop_assert_eq!(d, dist2(&[p[0] as f32, p[1] as f32, p[2] as f32], &q));
                }
            }
        }

        #[test]
        fn nearest_within_matches_brute_force_with_and_without_a_candidate(
            pts in cloud(), q in prop::array::uniform3(-25.0f32..25.0), r in 0.5f32..10.0, c in 0usize..400
        ) {
            let tree = KdTree::build(&pts);
            let expected = brute_knn(&pts, &q, 1, r * r).first().copied();
            let got = tree.nearest_within(&q, r * r);
            prop_assert_eq!(got.map(|g| g.1), expected);
            if !pts.is_empty() {
                let ci = c % pts.len();
                let p = pts[ci];
                let cd = dist2(&[p[0] as f32, p[1] as f32, p[2] as f32], &q);
                let got = tree.nearest_within_from(&q, r * r, Some((ci as u32, cd)));
                prop_assert_eq!(got.map(|g| g.1), expected);
            }
        }
    }

    #[test]
    fn renumbering_makes_indices_positions_in_leaf_order() {
        let pts: Vec<[f64; 3]> = (0..100).map(|i| [(i * 37 % 100) as f64, (i % 7) as f64, 0.0]).collect();
        let mut tree = KdTree::build(&pts);
        let reordered: Vec<[f64; 3]> = tree.order().iter().map(|&i| pts[i as usize]).collect();
        tree.renumber_in_leaf_order();
        let (i, d) = tree.nearest_within(&[37.0, 1.0, 0.0], 1.0).unwrap();
        assert_eq!(d, 0.0);
        assert_eq!(reordered[i as usize], [37.0, 1.0, 0.0]);
    }

    #[test]
    fn an_empty_tree_finds_nothing() {
        let tree = KdTree::build(&[]);
        let mut out = vec![(1.0, 1)];
        tree.knn(&[0.0; 3], 5, f32::INFINITY, &mut out);
        assert!(out.is_empty());
        assert_eq!(tree.nearest_within(&[0.0; 3], 100.0), None);
    }

    #[test]
    fn a_tree_built_on_a_pool_is_the_tree_built_serially() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for n in [0, 10, 2047, 2048, 5000, 20_011] {
            let pts: Vec<[f64; 3]> = (0..n)
                .map(|_| [rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0), rng.random_range(-2.0..6.0)])
                .collect();
            let serial = KdTree::build(&pts);
            for threads in [2, 3, 4] {
                let pool = crate::odometry::ThreadPool::new(threads).unwrap();
                let par = KdTree::build_with(&pts, Parallel::Pool(&pool));
                assert_eq!(par.indices, serial.indices, "{n} points, {threads} threads");
                assert_eq!(par.points, serial.points);
                assert_eq!(format!("{:?}", par.nodes), format!("{:?}", serial.nodes));
            }
        }
    }

    #[test]
    fn equal_distances_are_taken_in_leaf_order_with_and_without_a_bound() {
        // a grid: many neighbours at exactly equal distances
        let pts: Vec<[f64; 3]> = (0..400).map(|i| [(i % 20) as f64, (i / 20) as f64, 0.0]).collect();
        let tree = KdTree::build(&pts);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for q in [[5.0f32, 5.0, 0.0], [0.0, 0.0, 0.0], [9.5, 3.0, 0.0]] {
            for k in [1, 4, 5, 9, 13, 20] {
                tree.knn(&q, k, f32::INFINITY, &mut a);
                tree.knn(&q, k, 30.0, &mut b);
                assert_eq!(a, b, "{q:?} k={k}");
                assert_eq!(a.len(), k);
            }
        }
    }
}
