"""World files shipped with testbed (YAML), found beside the testbed package (testbed.world.packaged_world_files)."""
