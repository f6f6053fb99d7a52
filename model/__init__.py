"""ebca.model: spec, hybrid automaton, the method's rules, planner, channel, simulator."""
