"""Grocery packing (RoCoBench): two arms pack six items into a bin's slots, taking turns."""
