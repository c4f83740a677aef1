<!-- The two-spheres scene with the mirror sphere made of glass (IOR 1.5). -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res_x" value="320"/>
    <default name="res_y" value="240"/>
    <default name="mirror" value="glass"/>
    <include filename="two-spheres.xml"/>
</scene>
