"""The ALFRED knowledge of the kg policy: goal grounding, the plan model, recipes, subgoal templates."""
