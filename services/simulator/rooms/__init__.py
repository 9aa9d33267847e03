"""The rooms world: two rooms, a pressure plate that dispenses an axe, a log whose breaking opens an iron door, a gold
block to touch (Fujimura & Kaneko 2018's Minecraft task, section 4); see env.py and core.py."""
