<!-- A diffuse, textured sphere alone under two point lights: the scene of
     the `no-occlusion` switch (nothing can block a shadow ray whose light
     would count), and of the `no-emitter-hits` one (point lights only). -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res" value="256"/>

    <integrator type="timebound">
        <integer name="max_depth" value="8"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="35"/>
        <transform name="to_world">
            <lookat origin="0, 0.8, 4" target="0, 0, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="$res"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <shape type="sphere">
        <bsdf type="diffuse">
            <texture type="checkerboard" name="reflectance">
                <rgb name="color0" value="0.8, 0.25, 0.1"/>
                <rgb name="color1" value="0.9, 0.85, 0.7"/>
                <transform name="to_uv">
                    <scale x="8" y="4"/>
                </transform>
            </texture>
        </bsdf>
    </shape>

    <emitter type="point">
        <point name="position" x="3" y="3" z="3"/>
        <rgb name="intensity" value="30, 30, 30"/>
    </emitter>
    <emitter type="point">
        <point name="position" x="-3" y="1" z="2"/>
        <rgb name="intensity" value="8, 9, 12"/>
    </emitter>
</scene>
