"""Task families, one folder each, with a module per layer the family takes part in
(``symbolic``: domain, generator, plans; later ``sim``: scene, expert, success). Each module
sits in the layer it is named after; the registry in :mod:`sgdt.symbolic.tasks` finds them."""
