"""VBD's topological self-contact filters, computed with sparse matrix products.

Newton's VBD solver skips self-contact candidates between mesh elements that are close
in the mesh (``particle_topological_contact_filter_threshold``, 2 rings by default):

- a vertex v ignores every triangle that touches a one-ring neighbour of v (a vertex
  joined to v by an edge), except the triangles that touch v itself, which its
  detection kernels leave out anyway;
- an edge (a, b) ignores every edge with an end at a vertex next to a or b (other than
  a and b), except the edges that end at a or b.

Newton 1.9 builds these lists with Python loops over vertices and edges
(``tri_mesh_collision.build_*_n_ring_*_collision_filter``): about 0.25 s per garment of
1,000 vertices on one core, most of a cloth model's construction and, for a batch of
32 worlds, more host time than the batch's kernel launches leave to the GPU
(docs/performance.md, "Cloth worlds in one model"). :func:`topological_filters` gives
the same lists (the same sets, sorted per row, as Newton's ``set_to_csr`` writes them)
from three sparse products with :mod:`scipy.sparse`, for every world of a model at once.
``generators.cloth.sim.make_vbd_solver`` builds the solver with its own topological
filter off (threshold 1) and gives these lists to the collision pipeline's detector
(``set_collision_filter_list``), or, where that detector cannot be reached, to the
solver's public external filter maps (:func:`external_maps`); either way the detector's
lists are identical to the ones Newton would build.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class ContactFilters:
    """Per-row sorted candidate exclusions in CSR form (int32), as Newton stores them.

    Attributes:
        vertex_tris, vertex_tris_offsets: for vertex v, the triangles
            ``vertex_tris[vertex_tris_offsets[v]:vertex_tris_offsets[v + 1]]``.
        edge_edges, edge_edges_offsets: for edge e, the edges it ignores, likewise.
    """

    vertex_tris: np.ndarray
    vertex_tris_offsets: np.ndarray
    edge_edges: np.ndarray
    edge_edges_offsets: np.ndarray


def _bool_csr(m: sp.spmatrix) -> sp.csr_matrix:
    """``m`` as a CSR matrix of ones where it is non-zero, column indices sorted."""
    m = sp.csr_matrix(m)
    m.data = np.ones_like(m.data, dtype=np.int32)
    m.eliminate_zeros()
    m.sort_indices()
    return m


def _minus(m: sp.csr_matrix, mask: sp.csr_matrix) -> sp.csr_matrix:
    """The entries of ``m`` where ``mask`` is zero (both 0/1 matrices of one shape)."""
    return _bool_csr(m - m.multiply(mask))


def topological_filters(edge_indices: np.ndarray, tri_indices: np.ndarray,
                        particle_count: int) -> ContactFilters:
    """The two-ring vertex-triangle and edge-edge filters of a triangle mesh.

    Args:
        edge_indices: Newton's edge table, shape (E, 4): the two opposite vertices (or -1)
            then the edge's two ends (``model.edge_indices``).
        tri_indices: triangles, shape (T, 3) (``model.tri_indices``).
        particle_count: the model's particles (rows of the vertex filter).
    """
    edges = np.asarray(edge_indices, dtype=np.int64).reshape(-1, 4)[:, 2:4]
    tris = np.asarray(tri_indices, dtype=np.int64).reshape(-1, 3)
    n_v, n_e, n_t = int(particle_count), len(edges), len(tris)
    if n_e and (edges.min() < 0 or edges.max() >= n_v):
        raise ValueError(f"edge ends must be particle ids in [0, {n_v}), got "
                         f"[{edges.min()}, {edges.max()}]")
    ones = np.ones(2 * n_e, dtype=np.int32)
    # vertex x vertex: joined by an edge (no diagonal: an edge has two distinct ends)
    adj = _bool_csr(sp.coo_matrix((ones, (edges.ravel(), edges[:, ::-1].ravel())),
                                  shape=(n_v, n_v)))
    # vertex x triangle: the vertex is a corner of the triangle
    touch = _bool_csr(sp.coo_matrix((np.ones(3 * n_t, dtype=np.int32),
                                     (tris.ravel(), np.repeat(np.arange(n_t), 3))),
                                    shape=(n_v, n_t)))
    vt = _minus(_bool_csr(adj @ touch), touch)
    # edge x vertex: the vertex is one of the edge's ends
    ends = _bool_csr(sp.coo_matrix((ones, (np.repeat(np.arange(n_e), 2), edges.ravel())),
                                   shape=(n_e, n_v)))
    near = _minus(_bool_csr(ends @ adj), ends)   # next to a or b, not a or b
    ee = _minus(_bool_csr(near @ ends.T), _bool_csr(ends @ ends.T))
    return ContactFilters(vt.indices.astype(np.int32), vt.indptr.astype(np.int32),
                          ee.indices.astype(np.int32), ee.indptr.astype(np.int32))


def external_maps(filters: ContactFilters) -> tuple[dict[int, np.ndarray],
                                                     dict[int, np.ndarray]]:
    """The filters as ``SolverVBD``'s ``particle_external_vertex_contact_filtering_map``
    and ``particle_external_edge_contact_filtering_map`` (rows with no entry left out)."""
    def rows(flat: np.ndarray, offsets: np.ndarray) -> dict[int, np.ndarray]:
        keep = np.flatnonzero(np.diff(offsets))
        return {int(i): flat[offsets[i]:offsets[i + 1]] for i in keep}
    return (rows(filters.vertex_tris, filters.vertex_tris_offsets),
            rows(filters.edge_edges, filters.edge_edges_offsets))
