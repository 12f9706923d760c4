"""Dynamic programming: grids, costs, transition tables, value and policy iteration."""
