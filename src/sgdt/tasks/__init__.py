"""Task families, one folder each, with a module per layer the family takes part in
(``symbolic``: domain, generator, plans; ``sim``: its PyBullet scene, rules and success;
``monitor``: its perception). Each module sits in the layer it is named after; the registries
in :mod:`sgdt.symbolic.tasks`, :mod:`sgdt.sim.tasks` and :mod:`sgdt.monitor.tasks` find
them."""
