"""Exact geometry of two-dimensional rank-1 lattices (Dammertz & Keller, sections 2 and 4.2)."""
from .basis import gauss_reduce, hermite_basis, hex_bound_holds, min_dist2, point_count, reduced_basis
from .norm import SQUARE, Aspect
from .rank1 import Rank1Lattice
from .search import FAMILIES, SearchResult, fibonacci, search

__all__ = [
    "Aspect", "SQUARE", "Rank1Lattice", "SearchResult", "FAMILIES", "search", "fibonacci",
    "gauss_reduce", "hermite_basis", "reduced_basis", "min_dist2", "point_count", "hex_bound_holds",
]
