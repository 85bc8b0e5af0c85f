"""World files shipped with testbed (YAML), found with importlib.resources."""
