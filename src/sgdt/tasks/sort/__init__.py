"""Cube sorting (RoCoBench): three arms on a line of seven panels sort three cubes onto their
target panels, handing a cube over through a shared panel where its target is out of reach."""
