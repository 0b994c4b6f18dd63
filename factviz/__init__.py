"""factviz: review a whole registered lidar scene edge by edge in the browser, fix bad edges, export."""
