"""ebca.proofs: proof obligations from an automaton and a spec, and their solvers."""
