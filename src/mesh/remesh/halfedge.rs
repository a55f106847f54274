//! A compact index-based half-edge mesh (a corner table, Rossignac 2001) for the remesher.
//!
//! Face `f` owns half-edges `3f`, `3f + 1`, `3f + 2` in counter-clockwise order, so `next`
//! and `prev` are arithmetic; only the origin vertex and the opposite half-edge are stored.
//! Deleted faces and vertices go to free lists and are reused. Edges on a boundary or shared
//! by more than two faces, and vertices whose fan is not a single cycle, are *locked*: no
//! operation touches them, so the rest of the mesh can be treated as closed and manifold.

use crate::mesh::TriMesh;
use nalgebra::{Point3, Vector3};

pub(crate) const NONE: u32 = u32::MAX;

#[inline]
pub(crate) fn next(h: u32) -> u32 {
    if h % 3 == 2 { h - 2 } else { h + 1 }
}

#[inline]
pub(crate) fn prev(h: u32) -> u32 {
    if h % 3 == 0 { h + 2 } else { h - 1 }
}

#[inline]
pub(crate) fn face(h: u32) -> u32 {
    h / 3
}

pub(crate) struct HeMesh {
    pub pos: Vec<Point3<f64>>,
    /// Origin vertex of each half-edge; `NONE` for the half-edges of deleted faces.
    pub org: Vec<u32>,
    /// Opposite half-edge, `NONE` on boundary or non-manifold edges.
    pub opp: Vec<u32>,
    /// One outgoing half-edge per vertex, `NONE` for deleted (or unreferenced) vertices.
    pub out: Vec<u32>,
    /// Number of outgoing half-edges (the valence for unlocked vertices).
    pub valence: Vec<u32>,
    pub locked: Vec<bool>,
    free_faces: Vec<u32>,
    free_verts: Vec<u32>,
    pub live_verts: usize,
    pub live_faces: usize,
    mark: Vec<u32>,
    stamp: u32,
}

impl HeMesh {
    /// Build from an indexed mesh. Triangles with repeated or out-of-range indices are dropped.
    pub fn from_trimesh(mesh: &TriMesh) -> HeMesh {
        let nv = mesh.vertices.len();
        let mut org = Vec::with_capacity(mesh.triangles.len() * 3);
        for t in &mesh.triangles {
            let [a, b, c] = *t;
            let ok = a != b && b != c && c != a && t.iter().all(|&v| (v as usize) < nv);
            if ok {
                org.extend_from_slice(t);
            }
        }
        let nh = org.len();
        // Outgoing half-edges per vertex (CSR) as (destination, half-edge) pairs, to find
        // opposites with short sequential scans.
        let mut start = vec![0u32; nv + 1];
        for &v in &org {
            start[v as usize + 1] += 1;
        }
        for i in 0..nv {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut outgoing = vec![(0u32, 0u32); nh];
        for h in 0..nh as u32 {
            let v = org[h as usize] as usize;
            outgoing[fill[v] as usize] = (org[next(h) as usize], h);
            fill[v] += 1;
        }
        drop(fill);
        let outs = |v: u32| &outgoing[start[v as usize] as usize..start[v as usize + 1] as usize];
        let mut opp = vec![NONE; nh];
        let mut locked = vec![false; nv];
        for a in 0..nv as u32 {
            for &(b, h) in outs(a) {
                let same = outs(a).iter().filter(|e| e.0 == b).count();
                let mut back = outs(b).iter().filter(|e| e.0 == a);
                match (same, back.next(), back.next()) {
                    (1, Some(&(_, g)), None) => opp[h as usize] = g,
                    _ => {
                        locked[a as usize] = true;
                        locked[b as usize] = true;
                    }
                }
            }
        }
        let mut out = vec![NONE; nv];
        let mut valence = vec![0u32; nv];
        for v in 0..nv {
            let (s, e) = (start[v] as usize, start[v + 1] as usize);
            valence[v] = (e - s) as u32;
            if s < e {
                out[v] = outgoing[s].1;
            }
        }
        let live_verts = out.iter().filter(|&&h| h != NONE).count();
        let mut m = HeMesh {
            pos: mesh.vertices.clone(),
            org,
            opp,
            out,
            valence,
            locked,
            free_faces: Vec::new(),
            free_verts: Vec::new(),
            live_verts,
            live_faces: nh / 3,
            mark: vec![0; nv],
            stamp: 0,
        };
        // A vertex whose fan walk does not visit all its outgoing half-edges is a pinch point.
        for v in 0..nv {
            if m.out[v] != NONE && !m.locked[v] {
                let mut n = 0;
                m.for_each_out(v as u32, |_| n += 1);
                if n != m.valence[v] {
                    m.locked[v] = true;
                }
            }
        }
        m
    }

    /// Compacted output: live vertices in index order, live faces in index order.
    pub fn to_trimesh(&self) -> TriMesh {
        let mut remap = vec![NONE; self.pos.len()];
        let mut vertices = Vec::with_capacity(self.live_verts);
        for (v, &h) in self.out.iter().enumerate() {
            if h != NONE {
                remap[v] = vertices.len() as u32;
                vertices.push(self.pos[v]);
            }
        }
        let triangles = self
            .org
            .chunks_exact(3)
            .filter(|t| t[0] != NONE)
            .map(|t| {
                [
                    remap[t[0] as usize],
                    remap[t[1] as usize],
                    remap[t[2] as usize],
                ]
            })
            .collect();
        TriMesh::new(vertices, triangles)
    }

    #[inline]
    pub fn dest(&self, h: u32) -> u32 {
        self.org[next(h) as usize]
    }

    #[inline]
    pub fn face_alive(&self, f: u32) -> bool {
        self.org[3 * f as usize] != NONE
    }

    #[inline]
    pub fn p(&self, v: u32) -> Point3<f64> {
        self.pos[v as usize]
    }

    pub fn num_half_edges(&self) -> u32 {
        self.org.len() as u32
    }

    /// Visit the outgoing half-edges of an unlocked vertex, counter-clockwise.
    #[inline]
    pub fn for_each_out(&self, v: u32, mut f: impl FnMut(u32)) {
        let start = self.out[v as usize];
        let mut h = start;
        loop {
            f(h);
            h = self.opp[prev(h) as usize];
            if h == start || h == NONE {
                break;
            }
        }
    }

    /// Non-normalised normal of face `f`.
    #[inline]
    pub fn face_normal(&self, f: u32) -> Vector3<f64> {
        let i = 3 * f as usize;
        let [a, b, c] = [self.org[i], self.org[i + 1], self.org[i + 2]].map(|v| self.p(v));
        (b - a).cross(&(c - a))
    }

    #[inline]
    fn link(&mut self, h: u32, g: u32) {
        if h != NONE {
            self.opp[h as usize] = g;
        }
        if g != NONE {
            self.opp[g as usize] = h;
        }
    }

    fn alloc_face(&mut self) -> u32 {
        self.live_faces += 1;
        if let Some(f) = self.free_faces.pop() {
            f
        } else {
            let f = self.org.len() as u32 / 3;
            self.org.extend_from_slice(&[NONE; 3]);
            self.opp.extend_from_slice(&[NONE; 3]);
            f
        }
    }

    fn kill_face(&mut self, f: u32) {
        let i = 3 * f as usize;
        self.org[i..i + 3].fill(NONE);
        self.opp[i..i + 3].fill(NONE);
        self.free_faces.push(f);
        self.live_faces -= 1;
    }

    fn alloc_vertex(&mut self, p: Point3<f64>) -> u32 {
        self.live_verts += 1;
        if let Some(v) = self.free_verts.pop() {
            self.pos[v as usize] = p;
            self.locked[v as usize] = false;
            v
        } else {
            self.pos.push(p);
            self.out.push(NONE);
            self.valence.push(0);
            self.locked.push(false);
            self.mark.push(0);
            self.pos.len() as u32 - 1
        }
    }

    fn kill_vertex(&mut self, v: u32) {
        self.out[v as usize] = NONE;
        self.valence[v as usize] = 0;
        self.free_verts.push(v);
        self.live_verts -= 1;
    }

    /// Split the interior edge of half-edge `h` at `p`; returns the new vertex.
    pub fn split(&mut self, h: u32, p: Point3<f64>) -> u32 {
        let o = self.opp[h as usize];
        debug_assert!(o != NONE);
        let (h1, h2, o1, o2) = (next(h), prev(h), next(o), prev(o));
        let [a, b, c, d] = [h, h1, h2, o2].map(|e| self.org[e as usize]);
        let x = self.opp[h1 as usize];
        let y = self.opp[o1 as usize];
        let m = self.alloc_vertex(p);
        // (a, b, c) → (a, m, c) + (m, b, c); (b, a, d) → (b, m, d) + (m, a, d).
        self.org[h1 as usize] = m;
        self.org[o1 as usize] = m;
        let t2 = self.alloc_face();
        let t3 = self.alloc_face();
        let (g0, g1, g2) = (3 * t2, 3 * t2 + 1, 3 * t2 + 2);
        let (k0, k1, k2) = (3 * t3, 3 * t3 + 1, 3 * t3 + 2);
        for (e, v) in [(g0, m), (g1, b), (g2, c), (k0, m), (k1, a), (k2, d)] {
            self.org[e as usize] = v;
        }
        self.link(h, k0);
        self.link(o, g0);
        self.link(h1, g2);
        self.link(o1, k2);
        self.link(g1, x);
        self.link(k1, y);
        self.out[a as usize] = h;
        self.out[b as usize] = o;
        self.out[c as usize] = h2;
        self.out[d as usize] = o2;
        self.out[m as usize] = h1;
        self.valence[c as usize] += 1;
        self.valence[d as usize] += 1;
        self.valence[m as usize] = 4;
        m
    }

    /// Neighbours of `a` and `b` (both unlocked) other than the two opposite corners `c`, `d`
    /// of edge `ab`: the link condition for collapsing `ab` holds iff there are none.
    pub fn link_condition(&mut self, a: u32, b: u32) -> bool {
        self.stamp = self.stamp.wrapping_add(1);
        if self.stamp == 0 {
            self.mark.fill(0);
            self.stamp = 1;
        }
        let stamp = self.stamp;
        let start = self.out[a as usize];
        let mut h = start;
        loop {
            let q = self.dest(h);
            self.mark[q as usize] = stamp;
            h = self.opp[prev(h) as usize];
            if h == start {
                break;
            }
        }
        let mut common = 0;
        self.for_each_out(b, |h| {
            if self.mark[self.dest(h) as usize] == stamp {
                common += 1;
            }
        });
        common == 2
    }

    /// Collapse half-edge `h`: its origin is removed, its destination kept (at its position).
    /// The caller checks the link condition.
    pub fn collapse(&mut self, h: u32) {
        let o = self.opp[h as usize];
        let (h1, h2, o1, o2) = (next(h), prev(h), next(o), prev(o));
        let [a, b, c, d] = [h, h1, h2, o2].map(|e| self.org[e as usize]);
        let mut g = h;
        loop {
            self.org[g as usize] = b;
            g = self.opp[prev(g) as usize];
            if g == h {
                break;
            }
        }
        let [x1, x2, y1, y2] = [h1, h2, o1, o2].map(|e| self.opp[e as usize]);
        self.link(x1, x2);
        self.link(y1, y2);
        self.out[b as usize] = x2;
        self.out[c as usize] = x1;
        self.out[d as usize] = y1;
        self.valence[b as usize] = self.valence[b as usize] + self.valence[a as usize] - 4;
        self.valence[c as usize] -= 1;
        self.valence[d as usize] -= 1;
        self.kill_face(face(h));
        self.kill_face(face(o));
        self.kill_vertex(a);
    }

    /// Flip the interior edge of `h`: faces (a, b, c), (b, a, d) become (d, b, c), (c, a, d).
    pub fn flip(&mut self, h: u32) {
        let o = self.opp[h as usize];
        let (h1, h2, o1, o2) = (next(h), prev(h), next(o), prev(o));
        let [a, b, c, d] = [h, h1, h2, o2].map(|e| self.org[e as usize]);
        let x2 = self.opp[h2 as usize];
        let y2 = self.opp[o2 as usize];
        self.org[h as usize] = d;
        self.org[h2 as usize] = c;
        self.org[o as usize] = c;
        self.org[o2 as usize] = d;
        self.link(h, y2);
        self.link(o, x2);
        self.link(h2, o2);
        self.out[a as usize] = o1;
        self.out[b as usize] = h1;
        self.out[c as usize] = h2;
        self.out[d as usize] = o2;
        self.valence[a as usize] -= 1;
        self.valence[b as usize] -= 1;
        self.valence[c as usize] += 1;
        self.valence[d as usize] += 1;
    }

    /// Whether `w` is a neighbour of the unlocked vertex `v`.
    pub fn is_neighbour(&self, v: u32, w: u32) -> bool {
        let mut found = false;
        self.for_each_out(v, |h| found |= self.dest(h) == w);
        found
    }

    /// Check every structural invariant; used by the tests.
    #[cfg(test)]
    pub fn check_invariants(&self) {
        let nh = self.org.len() as u32;
        let mut faces = 0;
        for h in 0..nh {
            if self.org[h as usize] == NONE {
                continue;
            }
            if h % 3 == 0 {
                faces += 1;
            }
            let o = self.opp[h as usize];
            if o == NONE {
                assert!(self.locked[self.org[h as usize] as usize]);
                continue;
            }
            assert_eq!(self.opp[o as usize], h, "opp not symmetric at {h}");
            assert_eq!(self.org[o as usize], self.dest(h));
            assert_eq!(self.dest(o), self.org[h as usize]);
            assert_ne!(face(o), face(h));
        }
        assert_eq!(faces, self.live_faces);
        let mut counts = vec![0u32; self.pos.len()];
        for &v in &self.org {
            if v != NONE {
                counts[v as usize] += 1;
            }
        }
        let mut live = 0;
        for (v, &count) in counts.iter().enumerate() {
            let h = self.out[v];
            if h == NONE {
                assert_eq!(count, 0, "dead vertex {v} still referenced");
                continue;
            }
            live += 1;
            assert_eq!(self.org[h as usize], v as u32, "out[{v}] not outgoing");
            assert_eq!(self.valence[v], count, "valence of {v}");
            if !self.locked[v] {
                let mut n = 0;
                self.for_each_out(v as u32, |g| {
                    assert_eq!(self.org[g as usize], v as u32);
                    n += 1;
                });
                assert_eq!(n, count, "fan of {v} is not one cycle");
                assert!(n >= 3);
            }
        }
        assert_eq!(live, self.live_verts);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::mesh::test_octahedron as octahedron;

    #[test]
    fn split_collapse_flip_keep_invariants() {
        let mesh = octahedron();
        assert!(mesh.signed_volume_mm3() > 0.0);
        let mut m = HeMesh::from_trimesh(&mesh);
        m.check_invariants();
        assert!(m.locked.iter().all(|&l| !l));
        // Split every original edge once.
        let primary: Vec<u32> = (0..24).filter(|&h| m.opp[h as usize] > h).collect();
        for h in primary {
            {
                let (a, b) = (m.org[h as usize], m.dest(h));
                let mid = nalgebra::center(&m.p(a), &m.p(b));
                let v = m.split(h, mid);
                m.check_invariants();
                assert_eq!(m.dest(h), v);
            }
        }
        assert_eq!(m.live_faces, 32);
        assert_eq!(m.live_verts, 18);
        let out = m.to_trimesh();
        assert!((out.signed_volume_mm3() - mesh.signed_volume_mm3()).abs() < 1e-12);
        // Flip and collapse wherever allowed.
        let mut flips = 0;
        for h in 0..m.num_half_edges() {
            let o = m.opp[h as usize];
            if m.org[h as usize] == NONE || o < h {
                continue;
            }
            let (c, d) = (m.org[prev(h) as usize], m.org[prev(o) as usize]);
            let ok = m.valence[m.org[h as usize] as usize] > 3 && m.valence[m.dest(h) as usize] > 3;
            if ok && !m.is_neighbour(c, d) {
                m.flip(h);
                m.check_invariants();
                flips += 1;
            }
        }
        assert!(flips > 0);
        let mut collapses = 0;
        for h in 0..m.num_half_edges() {
            if m.org[h as usize] == NONE || m.live_verts <= 4 {
                continue;
            }
            let (a, b) = (m.org[h as usize], m.dest(h));
            if m.link_condition(a, b) {
                m.collapse(h);
                m.check_invariants();
                collapses += 1;
            }
        }
        assert!(collapses > 0);
        assert_eq!(m.live_verts, 4);
        assert_eq!(m.live_faces, 4);
    }

    #[test]
    fn boundary_and_pinch_vertices_are_locked() {
        let mut mesh = octahedron();
        mesh.triangles.pop(); // a hole: vertices 0, 3, 5 on its rim
        let m = HeMesh::from_trimesh(&mesh);
        m.check_invariants();
        let locked: Vec<usize> = (0..6).filter(|&v| m.locked[v]).collect();
        assert_eq!(locked, vec![0, 3, 5]);
        // Two octahedra sharing one vertex: a pinch.
        let mut two = octahedron();
        let mut second = octahedron();
        second.transform(|p| p + nalgebra::Vector3::new(2.0, 0.0, 0.0));
        two.vertices.extend(&second.vertices);
        // Vertex 1 of the second (at x = 1) is vertex 0 of the first.
        let map = |v: u32| if v == 1 { 0 } else { v + 6 };
        two.triangles
            .extend(second.triangles.iter().map(|t| t.map(map)));
        let m = HeMesh::from_trimesh(&two);
        m.check_invariants();
        assert!(m.locked[0]);
        assert_eq!(m.locked.iter().filter(|&&l| l).count(), 1);
    }
}
