"""Built-in component kinds of spatialactor: geometry encoders, fusion gates, position encodings
and the action head. Registered through :mod:`spatialactor_builtins.plugin` like any plugin."""
