"""Scenario files: the schema, its YAML toolkit and the fault declarations."""
