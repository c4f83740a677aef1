<!-- The classic test of time-restricted ray tracing: a mirror-like sphere and
     a diffuse, textured sphere with their shadows on a floor under two point
     lights. Units: metres; the camera looks down the -z axis at the origin. -->
<scene version="3.0.0">
    <default name="spp" value="16"/>
    <default name="res_x" value="320"/>
    <default name="res_y" value="240"/>
    <default name="mirror" value="mirror"/>

    <integrator type="timebound">
        <integer name="max_depth" value="8"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="40"/>
        <transform name="to_world">
            <lookat origin="0, 1.6, 6" target="0, 0.7, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res_x"/>
            <integer name="height" value="$res_y"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="gaussian"/>
        </film>
    </sensor>

    <bsdf type="conductor" id="mirror">
        <rgb name="specular_reflectance" value="0.9, 0.9, 0.9"/>
    </bsdf>
    <bsdf type="dielectric" id="glass">
        <float name="int_ior" value="1.5"/>
    </bsdf>
    <bsdf type="diffuse" id="checker">
        <texture type="checkerboard" name="reflectance">
            <rgb name="color0" value="0.8, 0.25, 0.1"/>
            <rgb name="color1" value="0.9, 0.85, 0.7"/>
            <transform name="to_uv">
                <scale x="8" y="4"/>
            </transform>
        </texture>
    </bsdf>
    <bsdf type="diffuse" id="floor">
        <texture type="checkerboard" name="reflectance">
            <rgb name="color0" value="0.2, 0.2, 0.22"/>
            <rgb name="color1" value="0.7, 0.7, 0.7"/>
            <transform name="to_uv">
                <scale x="10" y="10"/>
            </transform>
        </texture>
    </bsdf>

    <shape type="sphere">
        <point name="center" x="-1.1" y="0.8" z="0"/>
        <float name="radius" value="0.8"/>
        <ref id="$mirror"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="1.1" y="0.8" z="0.3"/>
        <float name="radius" value="0.8"/>
        <ref id="checker"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world">
            <rotate x="1" angle="-90"/>
            <scale value="8"/>
        </transform>
        <ref id="floor"/>
    </shape>

    <emitter type="point">
        <point name="position" x="-3" y="5" z="4"/>
        <rgb name="intensity" value="40, 38, 34"/>
    </emitter>
    <emitter type="point">
        <point name="position" x="4" y="4" z="2"/>
        <rgb name="intensity" value="14, 15, 18"/>
    </emitter>
</scene>
