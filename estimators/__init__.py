"""Built-in estimator plugins, registered through the `testbed.estimators` entry points."""
