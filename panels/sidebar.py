"""What every section of the "3DiFACE" sidebar tab shares: where it sits, under the main panel."""


class SidebarSection:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "3DiFACE"
    bl_parent_id = "THREEDIFACE_PT_main"


def short_list(names: list[str], limit: int = 6) -> str:
    """'a, b, c' or 'a, b, c, … (+4 more)': sidebar labels have little room."""
    if len(names) <= limit:
        return ", ".join(names)
    return ", ".join(names[:limit]) + f", … (+{len(names) - limit} more)"
