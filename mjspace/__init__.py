"""mjspace: cooperative manipulation by free-floating multi-arm space robots."""
