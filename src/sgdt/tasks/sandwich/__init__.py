"""Sandwich making (RoCoBench): two arms stack foods on a cutting board in recipe order."""
